# Held out from tuning (doc/pid_tuning.md): apply/release cycling slower and higher than
# the envelope suite's: 1.7 <-> 3.3 bar (2.5 +/- 0.8) at 1 Hz for four periods, each
# plateau 0.5 s, long enough to settle. 5.8 bar supply. Bar gauge.
reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold, square, hold, hold]
    segment_values_gauge_bar: [0.0,  2.5,  2.5,    2.5,  0.0]
    segment_durations_s:      [0.5,  1.0,  4.0,    1.0,  1.0]
    segment_amplitudes_bar:   [0.0,  0.0,  0.8,    0.0,  0.0]
    segment_frequencies_hz:   [0.0,  0.0,  1.0,    0.0,  0.0]
