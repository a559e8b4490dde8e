# Held out from tuning (doc/pid_tuning.md): small steps in the push-rod stroke region at
# values the envelope suite does not have: 0.4, 0.7, 0.9, 0.45, 1.1, 0.35 bar, 0.9 s each.
# 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  0.4,  0.7,  0.9,  0.45, 1.1,  0.35, 0.0]
    segment_durations_s:      [0.5,  0.9,  0.9,  0.9,  0.9,  0.9,  0.9,  0.9]
