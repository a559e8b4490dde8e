# Near-supply holds and a panic release: a charge to 5.0 bar, holds at 5.0 and 5.5 bar
# (0.3 bar below the 5.8 bar supply, where the supply flow chokes off and a charge is
# slowest), a panic release to 0 bar, re-application to 5.0 bar before the chamber has
# vented completely, and a second release. Exercises the top of the range, windup while
# the valve cannot deliver, and recovery after a full release. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  5.0,  5.5,  5.2,  0.0,  5.0,  5.5,  0.0]
    segment_durations_s:      [0.5,  1.5,  1.5,  1.0,  0.6,  1.5,  1.2,  1.2]
