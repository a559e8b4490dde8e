# The paper's own gain-scheduled MPC (Hu, Li, Deng 2021, sections 4.1-4.3, Table 2) on this
# project's plant: single-input second-order models (Eq. 3, realised as Eq. 5) at 2, 3 and
# 4 bar, one MPC (Eq. 15, the unconstrained solution, R1 = I) and one Kalman filter
# (Eq. 17-18) per point, blended by convex interpolation on the reference pressure.
# The models are this project's identified ones (lpv_identified.yaml, full precision);
# Table 1 (lpv_paper.yaml) does not run here (its 2 bar model has a pole outside the unit
# circle and a negative DC gain from the rounding of its printed digits: doc/mpc.md).
# Table 2's Kalman gains belong to Table 1's realisation: the filters take the Riccati
# gains of their own models. Reported beside the default on the whole suite:
#   airbrake compare --suite envelope --controllers pid gs_mpc gs_mpc:gs_mpc_paper.yaml
kalman_estimator:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_identified.yaml
    design_points_bar: [2.0, 3.0, 4.0]      # section 4.3
    prediction_horizons: [50.0, 60.0, 68.0] # Table 2 (unused by the estimator)
    control_horizons: [10.0, 12.0, 14.0]    # Table 2 (unused by the estimator)
    scheduling_variable: reference          # section 4.3
    blending: convex
    bumpless: true
    gain_mode: riccati                      # Eq. 17-18
gs_mpc:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_identified.yaml
    design_points_bar: [2.0, 3.0, 4.0]
    prediction_horizons: [50.0, 60.0, 68.0] # Table 2
    control_horizons: [10.0, 12.0, 14.0]    # Table 2
    scheduling_variable: reference
    blending: convex
    bumpless: true
    move_weight: 1.0                        # R1 = I (the paper gives no other)
    solver: closed_form                     # Eq. 15, the first move clamped to [-1, 1]
    u_min: -1.0
    u_max: 1.0
