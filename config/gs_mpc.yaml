# The gain-scheduled MPC (paper section 4) on the pilot-relay model of this valve
# (doc/mpc.md, section 11): the Kalman estimator of pilot pressure, chamber pressure and
# drift (kalman_estimator), the MPC scheduled along its prediction on the relay-chamber
# table identified from this plant at design points from 0 bar to near supply (gs_mpc).
# Both nodes must see the same model: the shared keys are repeated in both sections.
# The paper's own configuration: gs_mpc_paper.yaml.
kalman_estimator:
  ros__parameters:
    design: pilot_relay
    valve_model_path: plant.yaml            # the valve's parameters: its pilot stage
    relay_model_path: relay_chamber_identified.yaml
    pilot_process_noise_bar2: 1.0e-8        # the pilot model is the valve's own physics
    chamber_process_noise_bar2: 1.0e-3      # a fast filter: the chamber lags behind the
                                            # model by ~10 % in fast transients
    drift_process_noise: 1.0e-6             # heat exchange: changes over seconds
    measurement_noise_bar2: 1.0e-4          # 0.01 bar sensor noise
    flow_gain_spread: 0.15                  # the solenoids' air per duty learnt from the
                                            # chamber's answer to the pulses: a bore or
                                            # discharge coefficient off by 15 % otherwise
                                            # limit-cycles the holds (doc/mpc.md, 12.10)
gs_mpc:
  ros__parameters:
    design: pilot_relay
    valve_model_path: plant.yaml
    relay_model_path: relay_chamber_identified.yaml
    horizon_samples: 30                     # P: 0.3 s, five charge time constants
    move_blocks: [1.0, 1.0, 1.0, 2.0, 3.0, 4.0, 6.0, 12.0]
    move_weight_per_bar2: 1.0e-4
    terminal_weight: 60.0                   # the rest pressure counts as 0.6 s of error
    switching_cost: 0.02                    # a correction must pay for its switchings
    overshoot_allowance_bar: 0.01
    overshoot_guard_bar: 0.05
    rest_learning_rate: 0.3                 # offset-free holds: a rest outside the relay's
                                            # modelled dead band widens it (doc/mpc.md, 11.1)
    hold_end_preview_samples: 1             # the end of a hold is seen one sample ahead:
                                            # the solenoid opens 10 ms before the step, the
                                            # chamber moves only after it (doc/mpc.md, 11.1)
    speed_learning_prior_bar: 0.02          # the chamber's charge speed measured while the
                                            # inlet is fully open: a chamber of another
                                            # volume fills faster or slower than the table
                                            # (doc/mpc.md, 12.9)
    flow_gain_prior_bar: 0.3                # the MPC plans with the flow gains the
                                            # estimate's pilot shows (doc/mpc.md, 12.10)
    stale_estimate_periods: 5
