# ABS-style modulation with straight flanks: a triangle of +/-0.5 bar around 2.5 bar
# (2 to 3 bar) at 2 Hz for eight periods, i.e. ramps of 4 bar/s up and down with sharp
# reversals. Exercises ramp tracking without steady state and the reversal of the flow
# direction (supply to exhaust) twice a period. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, triangle, hold, hold]
    segment_values_gauge_bar: [0.0,  2.5,  2.5,      2.5,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,      1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  0.5,      0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  2.0,      0.0,  0.0]
