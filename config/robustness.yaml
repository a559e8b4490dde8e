# The plant population of `airbrake robustness --samples N` (issue 11, section 5;
# airbrake_ros/core/plant_distribution.py, doc/robustness.md): how far a real bench's
# valve, chamber and sensor may lie from config/plant.yaml. Each variable has a
# distribution:
#   {distribution: fixed, value: V}
#   {distribution: uniform, low: A, high: B}
#   {distribution: normal, mean: M, std: S}            (only where any value is physical)
#   {distribution: truncated_normal, mean: M, std: S, low: A, high: B}
# Variables left out stay at their plant.yaml value; the known ones and their physical
# ranges are in core/plant_distribution.py (VARIABLES). *_factor variables multiply the
# nominal value. Sample i is drawn from the seed and i alone: the same seed draws the same
# plants on every machine, for any N (--seed replaces it).
airbrake_robustness:
  description: "manufacturing and installation spread of the bench around config/plant.yaml"
  seed: 11
  distributions:
    # supply reservoir: the issue's robustness range (5.0 and 7.0 bar around 5.8)
    supply_pressure_gauge_bar: {distribution: uniform, low: 5.0, high: 7.0}
    # brake chamber: volumes +/- 25 % (the issue's range; spring rate / factor, so the
    # push rod strokes between the same pressures), then the return spring itself
    chamber_volume_factor: {distribution: uniform, low: 0.75, high: 1.25}
    chamber_spring_rate_factor: {distribution: truncated_normal, mean: 1.0, std: 0.1, low: 0.8, high: 1.2}
    chamber_spring_preload_factor: {distribution: truncated_normal, mean: 1.0, std: 0.1, low: 0.8, high: 1.2}
    pilot_volume_factor: {distribution: truncated_normal, mean: 1.0, std: 0.1, low: 0.8, high: 1.2}
    # orifice areas: +/- 5 % (1 sigma 2.5 %), a 0.8 mm bore +/- 0.02 mm
    supply_solenoid_area_factor: {distribution: truncated_normal, mean: 1.0, std: 0.025, low: 0.95, high: 1.05}
    exhaust_solenoid_area_factor: {distribution: truncated_normal, mean: 1.0, std: 0.025, low: 0.95, high: 1.05}
    relay_inlet_area_factor: {distribution: truncated_normal, mean: 1.0, std: 0.05, low: 0.9, high: 1.1}
    relay_exhaust_area_factor: {distribution: truncated_normal, mean: 1.0, std: 0.05, low: 0.9, high: 1.1}
    # discharge coefficients: sharp orifices 0.6-0.8 (the calibration anchors)
    supply_solenoid_discharge_coefficient: {distribution: uniform, low: 0.6, high: 0.8}
    exhaust_solenoid_discharge_coefficient: {distribution: uniform, low: 0.6, high: 0.8}
    relay_inlet_discharge_coefficient: {distribution: uniform, low: 0.6, high: 0.8}
    relay_exhaust_discharge_coefficient: {distribution: uniform, low: 0.6, high: 0.8}
    # direct-acting 2/2 solenoids switch in 2-5 ms
    supply_solenoid_time_constant_s: {distribution: uniform, low: 0.002, high: 0.005}
    exhaust_solenoid_time_constant_s: {distribution: uniform, low: 0.002, high: 0.005}
    # pressure sensor: up to the issue's 0.01 bar of noise; an offset within the
    # +/- 0.25 % of a 0-10 bar transducer's span
    sensor_noise_std_bar: {distribution: uniform, low: 0.0, high: 0.01}
    sensor_offset_bar: {distribution: truncated_normal, mean: 0.0, std: 0.0125, low: -0.025, high: 0.025}
