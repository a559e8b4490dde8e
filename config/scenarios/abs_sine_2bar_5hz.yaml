# ABS-style modulation at the fast end: a sine of +/-0.5 bar around 2 bar at 5 Hz for
# twenty periods (the rate of an ABS pressure modulator). Exercises the phase lag and the
# amplitude the loop can follow when a period (0.2 s) is only a few rise times of the
# valve. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, sine, hold, hold]
    segment_values_gauge_bar: [0.0,  2.0,  2.0,  2.0,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,  1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  0.5,  0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  5.0,  0.0,  0.0]
