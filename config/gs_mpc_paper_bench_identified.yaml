# The paper's gain-scheduled MPC (sections 4.1-4.3, Table 2 horizons, Eq. 15 unconstrained,
# R1 = I, convex interpolation by the reference) on the models this project's own pipeline
# identifies from the paper-bench preset (config/plant_paper_bench.yaml; the paper's
# experiment of section 3.2 on the twin, q-Markov Cover, full precision:
# lpv_paper_bench_identified.yaml). Beside config/gs_mpc_paper_bench.yaml (Table 1 and
# Table 2 as published) in doc/paper_reproduction.md. Table 2's Kalman gains belong to
# Table 1's models; the paper obtained them "in the process of the simulation" from the
# Riccati recursion (Eq. 17-18), which is what each filter here runs on its own model.
kalman_estimator:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_paper_bench_identified.yaml  # identified from the preset
    design_points_bar: [2.0, 3.0, 4.0]      # section 4.3
    prediction_horizons: [50.0, 60.0, 68.0] # Table 2 (unused by the estimator)
    control_horizons: [10.0, 12.0, 14.0]    # Table 2 (unused by the estimator)
    scheduling_variable: reference          # section 4.3
    blending: convex
    bumpless: true
    form: plain                             # Eq. 16 on the Eq. 5 realisation, as published
    gain_mode: riccati                      # Eq. 17-18 on this model (W = V = 1e-4, defaults)
    state_for_mpc: predicted                # Eq. 16 literally: x(k|k-1)
gs_mpc:
  ros__parameters:
    design: second_order
    lpv_model_path: lpv_paper_bench_identified.yaml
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
