# Held out from the GS-MPC's design (doc/mpc.md section 11): a 0.15 bar staircase in and
# above the push-rod stroke region, 0.6 -> 1.5 bar and back, 0.5 s steps. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  0.6,  0.75, 0.9,  1.05, 1.2,  1.35, 1.5,  1.35, 1.2,  1.05, 0.9,  0.75, 0.0]
    segment_durations_s:      [0.5,  1.0,  0.5,  0.5,  0.5,  0.5,  0.5,  0.5,  0.5,  0.5,  0.5,  0.5,  0.5,  0.8]
