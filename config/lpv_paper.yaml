# The paper's LPV model: Table 1 of Hu, Li, Deng, "Gain-Scheduled Model Predictive Control
# for a Commercial Vehicle Air Brake System", Processes 2021, 9, 899, section 3.2,
# "Parameters for the linear system identified under different target pressures",
# copied digit for digit. Eq. 3: G(z) = (theta1 z + theta2) / (z^2 + theta3 z + theta4),
# u = valve command (1) -> chamber pressure deviation (bar), sample time 0.01 s, identified
# at 5.8 bar supply with a 10th-order PRBS (multirate q-Markov Cover). Eq. 4/5 use
# alpha1 = theta3, alpha2 = theta2 (airbrake_ros.core.models.lpv.simplified).
# Caution: printed to 4 significant digits, these models are nearly integrating
# (1 + theta3 + theta4 = -0.0004, 0.001, 0.002), so their DC gains (-75.6, 30.7, 16.6) are
# rounding artefacts; a preset to compare against, not a model of this project's plant
# (that one is config/lpv_identified.yaml). Read with airbrake_ros.system.lpv_file.load_lpv;
# format: doc/lpv_model.md.
lpv_model:
  source: "paper Table 1"
  sample_time_s: 0.01
  input: {name: u, unit: "1"}
  output: {name: chamber_pressure_deviation, unit: bar}
  operating_points:
    - operating_point_gauge_bar: 2.0
      theta1: 0.01497
      theta2: 0.01529
      theta3: -1.923
      theta4: 0.9226
    - operating_point_gauge_bar: 3.0
      theta1: 0.01482
      theta2: 0.01585
      theta3: -1.912
      theta4: 0.913
    - operating_point_gauge_bar: 4.0
      theta1: 0.01474
      theta2: 0.01851
      theta3: -1.9
      theta4: 0.902
  metadata:
    reference: "Hu, Li, Deng, Processes 2021, 9, 899, Table 1 and Eq. 3-5"
    supply_pressure_gauge_bar: 5.8
    identification: "multirate q-Markov Cover, PRBS order 10 (inversed), PRBS period 0.12 s, magnitude 0.8, output sampled every 0.01 s"
    printed_significant_digits: 4
