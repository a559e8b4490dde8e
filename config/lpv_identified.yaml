lpv_model:
  source: "identified by airbrake identify (q-Markov Cover, 2026-12-13 07:46:54)"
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
    - 77.75337526148704
    - 78.04288701546929
    fit_ceiling_percent:
    - 83.23898907180309
    - 84.33511764869984
    - 80.6140265695093
    fit_steps_percent:
    - 62.50063829055008
    - 62.51608365707444
    - 65.93456830653311
    q:
    - 16
    - 16
    - 16
    bags:
    - /tmp/id05/bags/point_2bar
    - /tmp/id05/bags/point_3bar
    - /tmp/id05/bags/point_4bar
