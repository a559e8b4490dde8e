# The paper's gain-scheduled MPC as this project tuned it for the valve before the
# pilot-relay design (the default until issue 11): the Kalman filters (kalman_estimator)
# and the MPCs (gs_mpc) at the design points of section 4.3, on the LPV model identified
# from this plant, with two moves and a capped supply duty. Both nodes must see the same
# model, design points and horizons: the shared keys are repeated in both sections.
# Tuning and its reasons: doc/mpc.md, "Tuning on the nonlinear valve".
kalman_estimator:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_identified.yaml     # in config/; lpv_paper.yaml = Table 1
    design_points_bar: [2.0, 3.0, 4.0]      # section 4.3
    prediction_horizons: [50.0, 60.0, 68.0] # as gs_mpc (unused by the estimator)
    control_horizons: [2.0, 2.0, 2.0]       # as gs_mpc (unused by the estimator)
    scheduling_variable: reference          # the paper's; or estimate
    blending: convex
    bumpless: true
    gain_mode: steady_state                 # DARE gain; riccati = Eq. 17-18 recursion
    # W: a fast filter. The linear model is wrong by a factor of 2-3 in the direction it
    # is not identified for (supply and exhaust gains differ) and during the chamber's
    # stroke; a filter that trusts the measurement follows the chamber through both.
    process_noise_variance: 1.0e-2          # bar^2 per sample
    measurement_noise_variance: 1.0e-4      # bar^2: 0.01 bar sensor noise
gs_mpc:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_identified.yaml
    design_points_bar: [2.0, 3.0, 4.0]
    prediction_horizons: [50.0, 60.0, 68.0] # Table 2
    # Table 2 has M = 10/12/14; on this valve two moves (then held) overshoot 1.2 %
    # against 4.5 % and stay below 5 % in every robustness variant (doc/mpc.md, 8)
    control_horizons: [2.0, 2.0, 2.0]
    scheduling_variable: reference
    blending: convex
    bumpless: true
    # r1 of Eq. 8. Small: the plant integrates the command (pilot chamber), so the
    # command of a step is a pulse; a heavy move weight slows its end and overshoots.
    move_weight: 0.001
    # the constrained QP, solved exactly by the dual active-set method (0.07 ms median);
    # osqp solves the same QP by ADMM, inexactly at its tolerances on this ill-conditioned
    # Hessian; closed_form = Eq. 15, clamped
    solver: active_set
    u_min: -1.0                             # exhaust fully open
    # Supply duty limit: 0.15 fills the pilot at about the rate the relay can fill the
    # chamber (~15 bar/s). At full duty the pilot reaches supply pressure in 60 ms while
    # the chamber is still in its stroke, and no linear model predicts the overshoot
    # that follows (16-70 % measured); see doc/mpc.md.
    u_max: 0.15
    stale_estimate_periods: 5
