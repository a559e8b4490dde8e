# Ramps of 2 and 5 bar/s, up and down, each ending in a hold: 0.5 -> 4.0 bar at 2 bar/s,
# 4.0 -> 1.0 bar at 2 bar/s, 1.0 -> 4.5 bar at 5 bar/s, 4.5 -> 0.5 bar at 5 bar/s. The
# slow ramps a bench engineer uses to map a valve characteristic. Exercises the tracking
# lag on a ramp and the overshoot where a ramp ends in a hold. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, ramp, hold, ramp, hold, ramp, hold, ramp, hold, hold]
    segment_values_gauge_bar: [0.0,  0.5,  4.0,  4.0,  1.0,  1.0,  4.5,  4.5,  0.5,  0.5,  0.0]
    segment_durations_s:      [0.3,  1.0,  1.75, 0.8,  1.5,  0.8,  0.7,  0.8,  0.8,  0.8,  0.8]
