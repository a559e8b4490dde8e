# The baseline PID of the envelope suite (issue 11, section 3): the paper's Eq. 1 with the
# PWM rule of section 2.2 and the aids of core/control/pid.py, tuned on the whole
# `envelope` suite by tools/tune_pid.py (bounded Powell line searches, then Nelder-Mead)
# for the objective the GS-MPC is judged by: IAE and RMS error of every scenario against
# config/pid_paper.yaml's PID, and the issue's goals for overshoot, hold error, hold ripple,
# hold switchings and rise time. How and why, and the results: doc/pid_tuning.md.
# The search left the continuous feedback terms at 0: on this valve the pilot fill
# feed-forward and the hold trims (a sampled integral action at every hold) did better
# than any P, I or D on the chamber error (doc/pid_tuning.md, "What each aid is worth").
pid_controller:
  ros__parameters:
    kp_per_bar: 0.0                           # command per bar of error
    ki_per_bar_s: 0.0                         # command per bar second
    kd_s_per_bar: 0.0                         # command second per bar
    sample_time_s: 0.01                       # s; the sample time of the paper's models
    u_min: -1.0                               # valve command range
    u_max: 1.0
    feedforward_gain: 0.9925                  # share of the pilot target's change fed forward
    feedforward_lead_s: 0.0744                # s; pilot target ahead of a rising reference
    feedforward_vent_lead_s: 0.0305           # s; ... and of a falling one
    feedforward_lead_filter_s: 0.0275         # s; lag of the lead's derivative
    supply_pressure_gauge_bar: 5.8            # bar; the bench's supply (pilot fill model)
    pilot_rate_constant_per_s: 13.8           # 1/s; full-duty fill from vent / supply (abs)
    hold_band_bar: 0.0128                     # bar; rest once |e| is within it
    hold_release_band_bar: 0.0300             # bar; trim the pilot beyond it ...
    hold_settle_s: 0.2742                     # s; ... once the chamber had this to settle
    pwm_deadband: 0.1                         # paper section 2.2
