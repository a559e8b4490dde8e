# A fine staircase: 0.1 bar steps from 1.0 up to 1.5 bar and back down to 1.0 bar, each
# held 0.7 s. Exercises resolution: a step of the size of a few PWM pulses, the dead band,
# and a hold without limit cycle at every tread. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  1.0,  1.1,  1.2,  1.3,  1.4,  1.5,  1.4,  1.3,  1.2,  1.1,  1.0,  0.0]
    segment_durations_s:      [0.5,  1.2,  0.7,  0.7,  0.7,  0.7,  0.7,  0.7,  0.7,  0.7,  0.7,  0.7,  1.0]
