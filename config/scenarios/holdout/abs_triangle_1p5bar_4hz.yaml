# Held out from tuning (doc/pid_tuning.md): a fast, low triangle: 1.5 +/- 0.5 bar at 4 Hz
# (8 bar/s flanks) for sixteen periods. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, triangle, hold, hold]
    segment_values_gauge_bar: [0.0,  1.5,  1.5,      1.5,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,      1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  0.5,      0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  4.0,      0.0,  0.0]
