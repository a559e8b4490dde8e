# Held out from tuning (doc/pid_tuning.md): steps of sizes the envelope suite does not
# have, most of them from an intermediate hold: 0 -> 1.5, 3.5, 2.5, 4.5, 1.0, 3.0 and 0
# bar. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  1.5,  3.5,  2.5,  4.5,  1.0,  3.0,  0.0]
    segment_durations_s:      [0.5,  1.2,  1.2,  1.2,  1.2,  1.2,  1.2,  1.2]
