# Held out from the GS-MPC's design (doc/mpc.md section 11): a ramp up at 12 bar/s
# (0.6 -> 4.2 bar) and down at 6 bar/s, holds between. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, ramp, hold, ramp, hold, hold]
    segment_values_gauge_bar: [0.0,  0.6,  4.2,  4.2,  0.6,  0.6,  0.0]
    segment_durations_s:      [0.3,  1.0,  0.3,  1.0,  0.6,  1.0,  0.8]
