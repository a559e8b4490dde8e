# A staircase of 0.25 bar steps from 2.0 up to 4.0 bar and back down to 2.0 bar, each
# tread held 0.6 s, then 1.0 bar and vented. Exercises small steps across the middle of
# the range, where the gain schedule blends its design points (2, 3 and 4 bar), in both
# directions. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  2.0,  2.25, 2.5,  2.75, 3.0,  3.25, 3.5,  3.75, 4.0,  3.75, 3.5,  3.25, 3.0,  2.75, 2.5,  2.25, 2.0,  1.0,  0.0]
    segment_durations_s:      [0.5,  1.2,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.6,  0.8,  0.8]
