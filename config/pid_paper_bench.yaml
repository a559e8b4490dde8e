# The paper's baseline PID (Eq. 1, PWM rule of section 2.2) tuned for the paper-bench plant
# preset (config/plant_paper_bench.yaml), as the paper tuned its own ("the PID controller,
# which was tuned with the optimization parameters", section 5): on the paper's steps, by
# airbrake paper-bench tune-pid (Nelder-Mead from config/pid_paper.yaml's gains, 70
# evaluations; objective: IAE of every step plus 5 x the overshoot beyond 2 % of the step;
# re-tuned in session 5 for the preset with its pilot bleed: objective 3.74).
# Same structure as config/pid_paper.yaml: output clamp, conditional integration, integral
# separation, filtered derivative, none of the aids of config/pid.yaml.
# doc/paper_reproduction.md.
pid_controller:
  ros__parameters:
    kp_per_bar: 0.620                         # command per bar of error
    ki_per_bar_s: 1.396                       # command per bar second
    kd_s_per_bar: 0.05786                     # command second per bar
    derivative_filter_time_constant_s: 0.0040 # s; as config/pid_paper.yaml
    integral_band_bar: 0.9762                 # integrate only within 0.98 bar of target
    sample_time_s: 0.01                       # s; the sample time of the paper's models
    u_min: -1.0                               # valve command range
    u_max: 1.0
    feedforward_gain: 0.0                     # the aids of core/control/pid.py: off
    feedforward_lead_s: 0.0
    feedforward_vent_lead_s: 0.0
    hold_band_bar: 0.0
    hold_release_band_bar: 0.0
    hold_settle_s: 0.0
