# Ramps of 10 and 20 bar/s, up and down, each ending in a hold: 1.0 -> 4.0 bar at
# 10 bar/s, 4.0 -> 1.0 bar at 10 bar/s, 0.5 -> 4.5 bar at 20 bar/s, 4.5 -> 0.5 bar at
# 20 bar/s. 20 bar/s is close to what the fully open valve can do: exercises the use of
# the whole valve and the overshoot at the end of a fast ramp. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, ramp, hold, ramp, hold, hold, ramp, hold, ramp, hold, hold]
    segment_values_gauge_bar: [0.0,  1.0,  4.0,  4.0,  1.0,  1.0,  0.5,  4.5,  4.5,  0.5,  0.5,  0.0]
    segment_durations_s:      [0.3,  1.0,  0.3,  0.8,  0.3,  0.8,  0.8,  0.2,  0.8,  0.2,  0.8,  0.8]
