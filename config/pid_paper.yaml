# The paper's baseline PID (Eq. 1) with the PWM rule of section 2.2, as this project first
# tuned it: on the paper's step tests only (the chained 2/3/4 bar steps and a 4 bar step
# from rest), with output clamp, conditional integration and integral separation, none of
# the aids of config/pid.yaml. Kept as the reference the retuned PID is measured against
# (doc/pid_tuning.md). Use it with `--params-file config/pid_paper.yaml`.
pid_controller:
  ros__parameters:
    kp_per_bar: 0.7347                        # command per bar of error
    ki_per_bar_s: 2.1908                      # command per bar second
    kd_s_per_bar: 0.0662                      # command second per bar
    derivative_filter_time_constant_s: 0.0040 # s; 0 would be Eq. 1 literally
    integral_band_bar: 0.6003                 # integrate only within 0.6 bar of target
    sample_time_s: 0.01                       # s; the sample time of the paper's models
    u_min: -1.0                               # valve command range
    u_max: 1.0
    feedforward_gain: 0.0                     # the new aids of core/control/pid.py: off
    feedforward_lead_s: 0.0
    feedforward_vent_lead_s: 0.0
    hold_band_bar: 0.0
    hold_release_band_bar: 0.0
    hold_settle_s: 0.0
