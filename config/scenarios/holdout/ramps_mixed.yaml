# Held out from tuning (doc/pid_tuning.md): ramps at rates the envelope suite does not
# have, each ending in a hold: 0.8 -> 3.8 bar at 3 bar/s, 3.8 -> 1.4 bar at 8 bar/s,
# 1.4 -> 5.0 bar at 15 bar/s, 5.0 -> 2.0 bar at 3 bar/s. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, ramp, hold, ramp, hold, ramp, hold, ramp, hold, hold]
    segment_values_gauge_bar: [0.0,  0.8,  3.8,  3.8,  1.4,  1.4,  5.0,  5.0,  2.0,  2.0,  0.0]
    segment_durations_s:      [0.3,  1.0,  1.0,  0.8,  0.3,  0.8,  0.24, 0.8,  1.0,  0.8,  0.8]
