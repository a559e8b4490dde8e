# Held out from the GS-MPC's design (doc/mpc.md section 11): low-level ABS modulation,
# 1.5 +/- 0.4 bar at 3 Hz for twelve periods, a hold and a release. 5.8 bar supply.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, sine, hold, hold]
    segment_values_gauge_bar: [0.0,  1.5,  1.5,  1.5,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,  1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  0.4,  0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  3.0,  0.0,  0.0]
