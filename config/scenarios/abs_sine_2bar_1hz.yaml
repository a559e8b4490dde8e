# ABS-style modulation, slow and deep: a sine of +/-1 bar around 2 bar (1 to 3 bar) at
# 1 Hz for four periods, after a charge to the 2 bar centre. Exercises continuous tracking
# of the charge and exhaust flanks alike and the turn-arounds at 1 and 3 bar, where the
# command crosses the PWM dead band. 5.8 bar supply (the plant's default). Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, sine, hold, hold]
    segment_values_gauge_bar: [0.0,  2.0,  2.0,  2.0,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,  1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  1.0,  0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  1.0,  0.0,  0.0]
