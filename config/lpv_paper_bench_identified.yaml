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
      theta1: 0.15330144523677752
      theta2: -0.15217360533570753
      theta3: -1.9964240474738648
      theta4: 0.9964446830408156
    - operating_point_gauge_bar: 3.0
      theta1: 0.1448056081465008
      theta2: -0.1343523439328029
      theta3: -1.9540223571915578
      theta4: 0.9537616742888537
    - operating_point_gauge_bar: 4.0
      theta1: 0.1246752877030629
      theta2: -0.10503250272741596
      theta3: -1.916168220135468
      theta4: 0.9174764025257295
  metadata:
    kp_per_bar: 0.3
    prbs_order: 10
    prbs_magnitude: 0.8
    prbs_period_s: 0.12
    supply_pressure_gauge_bar: 5.8
