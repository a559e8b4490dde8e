# Held out from tuning (doc/pid_tuning.md): ABS-style sine modulation at a level and a
# frequency the envelope suite does not have: 3.0 +/- 0.75 bar at 2 Hz for eight periods,
# then a hold at 3 bar and a release. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, sine, hold, hold]
    segment_values_gauge_bar: [0.0,  3.0,  3.0,  3.0,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,  1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  0.75, 0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  2.0,  0.0,  0.0]
