# The paper's gain-scheduled MPC exactly as published (Hu, Li, Deng 2021, sections 4.1-4.3,
# 5, Tables 1 and 2), for the paper-bench plant preset (config/plant_paper_bench.yaml;
# doc/paper_reproduction.md). Against config/gs_mpc_paper.yaml (the same design on this
# project's own identified models, which the default plant needs) everything here is the
# paper's: Table 1's models (lpv_paper.yaml, Eq. 3 per point in the Eq. 5 realisation),
# Table 2's horizons and Kalman gains (predictor gains L of Eq. 16 on the plain model, one
# per design point), Eq. 15 unconstrained (R1 = I, no cap on the command beyond the valve's
# own range -1..1), convex interpolation by the reference pressure (section 4.3).
#   airbrake compare --params-file config/plant_paper_bench.yaml \
#       --controllers pid:pid_paper_bench.yaml gs_mpc:gs_mpc_paper_bench.yaml --out out/pb
kalman_estimator:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_paper.yaml          # Table 1, digit for digit
    design_points_bar: [2.0, 3.0, 4.0]      # section 4.3
    prediction_horizons: [50.0, 60.0, 68.0] # Table 2 (unused by the estimator)
    control_horizons: [10.0, 12.0, 14.0]    # Table 2 (unused by the estimator)
    scheduling_variable: reference          # section 4.3
    blending: convex
    bumpless: true
    form: plain                             # Eq. 16 on the Eq. 5 model, where Table 2's L lives
    gain_mode: fixed                        # Table 2's gains, not a Riccati gain of our own
    fixed_gain_preset: paper_table2         # [5.5, 4.3], [9.2, 7.3], [9.6, 8.4] at 2, 3, 4 bar
    state_for_mpc: predicted                # Eq. 16 literally: x(k|k-1)
gs_mpc:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_paper.yaml
    design_points_bar: [2.0, 3.0, 4.0]
    prediction_horizons: [50.0, 60.0, 68.0] # Table 2
    control_horizons: [10.0, 12.0, 14.0]    # Table 2
    scheduling_variable: reference
    blending: convex
    bumpless: true
    move_weight: 1.0                        # R1 = I (the paper gives no other)
    solver: closed_form                     # Eq. 15, unconstrained
    u_min: -1.0                             # the valve's range, no tighter cap
    u_max: 1.0
