# Held out from the GS-MPC's design (doc/mpc.md section 11): steps of sizes and from
# intermediate holds the envelope suite does not have, 1 s holds. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, hold, hold, hold, hold, hold]
    segment_values_gauge_bar: [0.0,  1.2,  3.8,  2.2,  4.6,  0.8,  0.0]
    segment_durations_s:      [0.5,  1.0,  1.0,  1.0,  1.0,  1.0,  1.0]
