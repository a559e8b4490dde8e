# Held out from tuning (doc/pid_tuning.md): 0.5 bar steps 0.5 -> 4.5 -> 0.5 bar, 0.6 s
# treads (between the envelope suite's 0.25 bar staircase and its big steps). 5.8 bar
# supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds: [hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold,
                    hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 4.0, 3.5,
                               3.0, 2.5, 2.0, 1.5, 1.0, 0.5, 0.0]
    segment_durations_s: [0.5, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6,
                          0.6, 0.6, 0.6, 0.6, 0.6, 0.8]
