# Identified from config/plant_paper_bench.yaml with the paper's experiment (section 3.2) on the offline twin:
#   airbrake paper-bench identify --out config/lpv_paper_bench_identified.yaml
# (doc/paper_reproduction.md)
lpv_model:
  source: "identified from config/plant_paper_bench.yaml on the offline twin (analysis.paper_bench.identified_lpv, q-Markov Cover)"
  sample_time_s: 0.01
  input: {name: u, unit: "1"}
  output: {name: chamber_pressure_deviation, unit: bar}
  operating_points:
    - operating_point_gauge_bar: 2.0
      theta1: 0.15598909795281715
      theta2: -0.15414437609745915
      theta3: -1.9948063930615474
      theta4: 0.994797329508892
    - operating_point_gauge_bar: 3.0
      theta1: 0.12578133280720588
      theta2: -0.10587279471404809
      theta3: -1.9031113280245515
      theta4: 0.9023451588697303
    - operating_point_gauge_bar: 4.0
      theta1: 0.17028327562478626
      theta2: -0.16823289191677493
      theta3: -1.9914860717669893
      theta4: 0.9916836150424722
  metadata:
    kp_per_bar: 0.3
    prbs_order: 10
    prbs_magnitude: 0.8
    prbs_period_s: 0.12
    supply_pressure_gauge_bar: 5.8
