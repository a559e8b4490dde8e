# The paper-bench plant preset (issue 15; doc/paper_reproduction.md): the same
# first-principles plant as config/plant.yaml (airbrake_ros.core.plant), with the values
# below in place of the default's, chosen so that the paper's own identification
# experiment (section 3.2: order-10 inverse-repeat PRBS, 0.12 s bits, magnitude 0.8, a P
# controller of 0.3 /bar holding 2, 3 and 4 bar, 5.8 bar supply) comes as close to Table 1
# as this plant structure allows. Use it OVER the default file:
#   airbrake bench --params-file config/plant_paper_bench.yaml ...
#   airbrake identify --params-file config/plant_paper_bench.yaml ...
# Fitted by airbrake paper-bench fit (Latin hypercube of 40 sets within e^0.8 of a
# least-squares start, then the best kept; objective: pole errors at 3/4 bar in units of
# 0.01 plus step-response NRMSEs in units of 10 %), under nice -n 10; then the pilot bleed
# added and scanned (session 5, objective 136 -> 108). What it reaches and misses (poles
# within 0.024 / 0.009 of Table 1 at 3 / 4 bar, step NRMSE 20-91 %; FMVSS 121 S5.3.3 apply
# met at 0.34 s, S5.3.4 release missed at 0.69 s): doc/paper_reproduction.md.
# Why no parameter set reaches every goal under that experiment (Table 1's own models
# leave 0-5.8 bar in it; relay band, relay rate and pilot rate trade the 3 bar slow pole
# and theta1 against the step gain), and why this set is still the closest (lowest
# objective of a 13-plant sweep): section 2.4 there, `airbrake paper-bench pareto`.
plant_sim:
  ros__parameters:
    # --- pilot chamber: smaller than the default's 5 cm^3, so the pilot integrates the
    # solenoid flow ~1.5 times faster (Table 1's integrating gain, ~40-46 bar/s per unit
    # command, is above what the 0.8 PRBS identifies on the default plant). 3.4 cm^3 is a
    # 20 mm diaphragm over a ~8 mm cavity plus passages: an ITV-size pilot.
    pilot_volume_m3: 3.435e-06
    # --- pilot bleed to atmosphere, always open (the default plant has none). Table 1's
    # slow poles below 1 (0.987 / 0.972 at 10 ms) say the paper's valve does not hold its
    # pilot with the command at zero. Cd*A = 0.012 mm^2: a 0.15 mm orifice at Cd 0.7 (or
    # the equivalent leakage of the pilot's seats and seals); on 3.4 cm^3 the pilot decays
    # with 1.4 s while the bleed is choked, and it consumes 0.7 L/min (ANR) at 4 bar.
    # Scanned 1e-8 .. 3e-8 with the other values held: 1.2e-8 gives the lowest objective
    # (4 bar poles within 0.009; the 3 bar slow pole stays at 1.005 for every bleed).
    pilot_bleed_effective_area_m2: 1.2e-08
    # --- relay stage. Inlet as the default (12 mm^2, a 3.9 mm equivalent orifice, ~670 L/min
    # ANR); band slightly narrower (1.27 bar instead of 1.41). Exhaust smaller than the
    # default's quick-release port (20 mm^2 instead of 30: a 5 mm equivalent orifice, the
    # exhaust seat of a mid-size relay) with a narrow 0.17 bar band, so that charging and
    # venting lags are closer to each other (a symmetric PRBS identifies their average).
    relay_inlet_area_m2: 1.2e-05
    relay_inlet_full_opening_m: 1.35e-03
    relay_exhaust_area_m2: 2.0e-05
    relay_exhaust_full_opening_m: 2.0e-04
    # --- brake chamber: the dead volume as the default (0.098 L: clearance, port, short
    # hose); a larger volume at full stroke, 0.94 L (type 24 at a 54 mm stroke, inside its
    # 2.5 in / 64 mm maximum; or a type 30 at 43 mm): the slower chamber lag of the paper's
    # bench (Table 1's fast pole 0.92-0.93 at 10 ms). With the default return spring the
    # push rod reaches full stroke at 0.64 bar gauge: 2, 3 and 4 bar stay in regime 3.
    chamber_dead_volume_m3: 9.809e-05
    chamber_full_stroke_volume_m3: 9.385e-04
