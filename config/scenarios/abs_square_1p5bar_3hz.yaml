# ABS-style apply/release cycling: a square wave between 1.0 and 2.0 bar (1.5 +/- 0.5)
# at 3 Hz for twelve periods, i.e. 1 bar steps up and down every 0.167 s, shorter than a
# settling time. Exercises repeated fast charges and releases in the lower part of the
# range, the overshoot of each, and how often the solenoids switch. 5.8 bar supply.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, square, hold, hold]
    segment_values_gauge_bar: [0.0,  1.5,  1.5,    1.5,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,    1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  0.5,    0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  3.0,    0.0,  0.0]
