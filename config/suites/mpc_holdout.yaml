# Profiles held out from the GS-MPC's design (doc/mpc.md section 11): the PID's held-out
# suite (envelope_holdout, never run during the MPC's design) and four more of other
# step sizes, levels, frequencies and ramp rates. 5.8 bar supply.
airbrake_suite:
  ros__parameters:
    description: "profiles held out from the GS-MPC's design at 5.8 bar supply"
    scenarios:
      - holdout/steps_odd_sizes
      - holdout/abs_sine_3bar_2hz
      - holdout/abs_square_2p5bar_1hz
      - holdout/abs_triangle_1p5bar_4hz
      - holdout/low_pressure_fine
      - holdout/staircase_0p5bar
      - holdout/ramps_mixed
      - holdout/steps_between_holds
      - holdout/abs_sine_1p5bar_3hz
      - holdout/ramps_12_and_6bar_s
      - holdout/staircase_0p15bar_low
