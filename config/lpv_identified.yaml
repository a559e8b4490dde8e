lpv_model:
  source: "identified by airbrake identify (q-Markov Cover, 2026-12-13 06:30:18)"
  sample_time_s: 0.01
  input: {name: u, unit: "1"}
  output: {name: chamber_pressure_deviation, unit: bar}
  operating_points:
    - operating_point_gauge_bar: 2.0
      theta1: 0.05291671732533147
      theta2: 0.123716668503309
      theta3: -1.6686427465521447
      theta4: 0.6669262026749397
    - operating_point_gauge_bar: 3.0
      theta1: 0.06227584251896479
      theta2: 0.1479975001229622
      theta3: -1.6301986082347
      theta4: 0.628061193647699
    - operating_point_gauge_bar: 4.0
      theta1: 0.11591459959670267
      theta2: 0.09922200090261746
      theta3: -1.6082967654055764
      theta4: 0.6059508407803798
  metadata:
    fit_prbs_percent:
    - 77.80729471083461
    - 77.75337526148702
    - 78.04288701546926
    fit_steps_percent:
    - 62.50063829055007
    - 62.51608365707422
    - 65.93456830653321
    q:
    - 16
    - 16
    - 16
    bags:
    - /tmp/id03/bags/point_2bar
    - /tmp/id03/bags/point_3bar
    - /tmp/id03/bags/point_4bar
