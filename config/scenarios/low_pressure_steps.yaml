# Low-pressure holds and steps between 0.3 and 1.2 bar: the push-rod stroke region, where
# the chamber volume grows with the pressure, the gain of the valve is the lowest, and one
# PWM pulse moves the pressure the most relative to the target. Up and down, from the
# vented chamber and between holds (0.3, 0.6, 1.2, 0.8, 0.3, 1.0, 0.5 bar), then vented.
# 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  0.3,  0.6,  1.2,  0.8,  0.3,  1.0,  0.5,  0.0]
    segment_durations_s:      [0.5,  1.5,  1.2,  1.2,  1.2,  1.2,  1.2,  1.2,  1.0]
