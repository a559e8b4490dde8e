# Physical parameters of the simulated valve + brake chamber (airbrake_ros.core.plant,
# PlantParameters); the model and its calibration: doc/plant_model.md. Every key is a
# PlantParameters field; the plant_sim node adds its own (non-physical) keys to this
# section and builds PlantParameters with ignore_unknown=True.
# Sources: "anchors" = /work/shared/notes/calibration-anchors.md (FMVSS 121, trade
# figures for brake chambers, orifice flow); "paper" = Hu, Li, Deng, Processes 2021.
# Calibration numbers quoted below are what this simulator gives with these values.
plant_sim:
  ros__parameters:
    # --- gas and environment
    atmospheric_pressure_pa: 101325.0          # ISO standard atmosphere at sea level
    supply_pressure_gauge_pa: 5.8e+05          # paper sections 3.2 and 5: 5.8 bar supply
    supply_temperature_k: 293.15               # assumption: bench reservoir at room temperature (20 degC)
    ambient_temperature_k: 293.15              # assumption: laboratory and chamber walls at 20 degC
    heat_capacity_ratio: 1.4                   # dry air, textbook value (anchors: gamma 1.4, critical ratio 0.528)
    gas_constant_j_per_kg_k: 287.05            # dry air: 8.314462 J/(mol K) / 0.0289647 kg/mol
    laminar_pressure_ratio: 0.999              # numerical: linear blend of the flow to zero over the last 0.1 % of pressure ratio (finite slope at equal pressures); changes the isentropic flow only where dp < 0.007 bar at supply pressure
    # --- pilot solenoids, driven directly by PWM (valve electronics removed, paper section 6)
    supply_solenoid_time_constant_s: 0.003     # assumption: small direct-acting 2/2 solenoids switch in 2-5 ms; the lag also averages the PWM carrier
    exhaust_solenoid_time_constant_s: 0.003    # assumption: same solenoid type as the supply one
    supply_solenoid_area_m2: 5.0e-07           # assumption: 0.8 mm orifice; pilot fills 0 -> 4 bar in 46 ms at full duty, pilot gain ~59 bar/s per unit duty at 4 bar (paper's Table 1 under a P controller implies ~42-47, see the note)
    exhaust_solenoid_area_m2: 5.0e-07          # assumption: 0.8 mm orifice; pilot vents 5.8 -> 0.35 bar in 0.12 s, ~48 bar/s per unit duty at 4 bar
    supply_solenoid_discharge_coefficient: 0.7 # anchors: sharp orifices 0.6-0.8
    exhaust_solenoid_discharge_coefficient: 0.7 # anchors: sharp orifices 0.6-0.8
    # --- pilot chamber
    pilot_volume_m3: 5.0e-06                   # assumption: a few cm^3 above a 20 mm diaphragm (about 10 mm cavity height plus passages)
    pilot_bleed_effective_area_m2: 0.0         # none: an ITV-class pilot holds its pressure with both solenoids closed (a bleed to atmosphere is a preset option, config/plant_paper_bench.yaml)
    # --- relay stage (pilot pressure above the diaphragm, output pressure below)
    relay_diaphragm_area_m2: 3.14e-04          # assumption: 20 mm effective diaphragm diameter
    spool_mass_kg: 0.015                       # assumption: diaphragm plate, stem and poppet, about 15 g
    spool_spring_rate_n_per_m: 3.0e+04         # assumption: with the diaphragm area, 1.05 mm of travel per bar of pilot-output difference
    spool_damping_n_s_per_m: 30.0              # assumption: damping ratio 0.71 at the 225 Hz natural frequency of mass and spring
    spool_stroke_limit_m: 2.0e-03              # assumption: +/- 2 mm end stops (1.9 bar of pressure difference), beyond full opening of both ports
    relay_overlap_m: 2.0e-05                   # chosen: deadband +/- 0.019 bar (0.33 % of the 5.8 bar full scale), inside the +/- 1 % FS linearity of SMC ITV regulators (anchors)
    relay_inlet_full_opening_m: 1.5e-03        # chosen: inlet proportional band 1.41 bar, the widest that leaves the fully-open 0 -> 4.1 bar charge unaffected; gives the longest small-signal lag the timings allow (69 ms at 4 bar; paper's fast mode 0.12 s)
    relay_exhaust_full_opening_m: 5.0e-04      # chosen: exhaust proportional band 0.46 bar, so that the release tail below 0.5 bar stays fast
    relay_inlet_area_m2: 1.2e-05               # calibrated: 0 -> 4.1 bar gauge in 0.25 s, 10-90 % of 0 -> 4 bar in 0.16 s (FMVSS 121 S5.3.3: 0.45 s, an upper bound); 3.9 mm equivalent orifice, 670 L/min (ANR) choked from 5.8 bar gauge
    relay_exhaust_area_m2: 3.0e-05             # calibrated: release 5.8 -> 0.35 bar gauge in 0.32 s (FMVSS 121 S5.3.4: 0.55 s); 6.2 mm equivalent orifice (quick-release exhaust larger than the inlet)
    relay_inlet_discharge_coefficient: 0.7     # anchors: sharp orifices 0.6-0.8
    relay_exhaust_discharge_coefficient: 0.7   # anchors: sharp orifices 0.6-0.8
    # --- brake chamber (paper Eq. 2)
    chamber_diaphragm_area_m2: 0.0155          # anchors: type 24 = 24 in^2 effective area
    chamber_dead_volume_m3: 1.0e-04            # assumption (not published): ~5 mm clearance under the domed housing (0.08 L) plus outlet port and a short hose (0.02 L)
    chamber_full_stroke_volume_m3: 6.9e-04     # assumption: V02 = V01 + A_b * 38 mm, an applied stroke of 1.5 in (anchors: ~0.66 in takes up shoe clearance, 2 in is the type 30 adjustment limit)
    chamber_spring_preload_n: 230.0            # assumption (not published): push rod starts at 0.15 bar gauge (return spring plus brake return springs)
    chamber_spring_rate_n_per_m: 1.4e+04       # assumption (not published): full stroke at 0.49 bar gauge, so the paper's 2-4 bar operating points all lie in regime 3 (Table 1's fast poles are alike at 2, 3, 4 bar)
    chamber_heat_transfer_coefficient_w_per_m2_k: 20.0 # textbook range 5-50 W/(m^2 K) for natural or weakly forced convection in gas; thermal time constant ~3 s at 4 bar: charge and release nearly adiabatic, holds relax to wall temperature
    chamber_wall_area_m2: 0.05                 # assumption: domed housing (~1.3 A_b) plus diaphragm (A_b) plus side walls
    # --- numerics
    integration_substeps: 2                    # numerical: two 0.5 ms sub-steps per 1 ms step; chamber pressure within 0.019 bar (0.3 % FS) of a Radau rtol 1e-8 reference on charge/hold/discharge (one sub-step: 0.038 bar)
    # --- the valve side's protection (doc/safety.md; not physical: plant_sim's own keys)
    safe_state: hold                           # command timeout, disarmed: the holding loop keeps the chamber pressure measured when it began
    command_timeout_s: 0.1                     # no accepted command for 10 control periods: safe state
    command_expiry_s: 0.012                    # a command's duties last one control period and the jitter, then both solenoids close (the pilot holds): a late or dead controller's last full-duty command does not go on filling the pilot (doc/safety.md section 2)
    realtime_priority: 20                      # realtime: SCHED_FIFO (root; else normal, logged), as the CAN module: the valve's electronics have their own processor (doc/safety.md section 9.4)
    command_watch_s: 0.025                     # realtime: safe state 2.5 periods after the owner's last accepted command, on its own timer (doc/safety.md section 9.4: false trips measured under load)
    hold_gain_per_bar: 3.0                     # holding loop without a pilot sensor, tuned on this plant (doc/safety.md section 2): settles within 0.01 bar
    hold_damping_s_per_bar: 0.08               # ... its rate term: stops a pilot that ran ahead of the chamber
    hold_deadband: 0.02                        # ... quiet inside 0.007 bar
    hold_pilot_gain_per_bar: 5.0               # holding loop with the valve's pilot sensor (plant_sim has it): pilot loop, full duty beyond 0.2 bar of pilot error
    hold_pilot_chamber_gain: 2.0               # ... pilot target = held + 2 x chamber error - 0.02 s x chamber rate
    hold_pilot_rate_s: 0.02
    hold_pilot_deadband: 0.05                  # ... quiet with the pilot within 0.01 bar of its target
    max_chamber_pressure_gauge_pa: 6.0e+05     # envelope: the bench's rated chamber pressure (with 5.8 bar supply the supply itself is the limit)
    max_supply_fraction: 1.0                   # envelope relative to the measured supply
    envelope_hysteresis_pa: 2.0e+04            # after a trip vent to 0.2 bar below the limit, then hold, latched until /brake/valve/reset
    over_pressure_latch: true
    arm_at_start: false                        # apply nothing until /brake/valve/arm (airbrake bench arms it)
    command_owner: ""                          # none until /brake/valve/switch_owner (airbrake bench names its controller)
    max_command_age_s: 0.1                     # a command answering a sample older than 10 periods (the watchdog) is stale
    emergency_stop_state: vent                 # /brake/emergency_stop or /brake/valve/emergency_stop: the brake releases
