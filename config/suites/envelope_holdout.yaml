# Held-out variants of the envelope suite (doc/pid_tuning.md): the same kinds of profile
# at step sizes, levels, modulation frequencies and ramp rates the envelope suite does not
# have, for checking that a controller tuned on `envelope` was not fitted to its
# scenarios. The files are in config/scenarios/holdout/. Run with
# `airbrake compare --suite envelope_holdout --out DIR`.
airbrake_suite:
  ros__parameters:
    description: "held-out variants of the envelope suite at 5.8 bar supply"
    scenarios:
      - holdout/steps_odd_sizes
      - holdout/abs_sine_3bar_2hz
      - holdout/abs_square_2p5bar_1hz
      - holdout/abs_triangle_1p5bar_4hz
      - holdout/low_pressure_fine
      - holdout/staircase_0p5bar
      - holdout/ramps_mixed
