# valve_emulator (airbrake_ros.can.valve_emulator): the valve's CAN I/O module emulated
# with the nonlinear plant of plant_sim. Its physical parameters come from the plant_sim
# section (config/plant.yaml and overrides): the simulator and the emulator model one
# valve. Every key below belongs to EmulatorSettings, CanBusSettings or the module's own
# ValveDriverParameters.
valve_emulator:
  ros__parameters:
    # --- the bus: as can_bridge
    interface: socketcand
    channel: can0
    host: 127.0.0.1
    port: 29536                 # `airbrake bench --bench can` passes the hub's port
    bitrate: 250000
    send_timeout_s: 0.005
    connect_timeout_s: 0.2
    dbc_file: ""
    # --- the module
    integration_step_s: 0.001   # as plant_sim (paper section 5: 1 ms)
    status_period_s: 0.01       # pressures and state every 10 ms, the controllers' sample time
    status_on_command: false    # true: also answer every command at once (round-trip benchmark)
    initial_chamber_pressure_gauge_pa: 0.0
    sensor_noise_std_pa: 0.0    # as plant_sim's default: noise-free sensor
    noise_seed: 1
    max_counter_delta: 3
    # the module's own watchdog: no valid command frame for 30 ms (three control periods)
    # -> hold: the module's holding loop keeps the chamber pressure measured when the hold
    # began. The bridge sends a frame every period (the controller's, or its own hold while
    # the controller is silent for 30 ms, its DDS deadline), so this trips only when the
    # bridge or the bus is gone: measured in the fault campaign (kill_bridge), 0.1 s let
    # the valve run on the last command for 100 ms after the bridge died
    safe_state: hold
    command_timeout_s: 0.03
    # the module's pressure envelope (doc/safety.md): above it the supply closes and the valve
    # vents; a module has no reset input, so it resumes below the hysteresis and the bridge
    # (which sees the same pressures) latches the fault until its reset service
    max_chamber_pressure_gauge_pa: 6.0e+05
    max_supply_fraction: 1.0
    envelope_hysteresis_pa: 2.0e+04
    over_pressure_latch: false
    # --- fault injection (tests): also on request by EMULATOR_FAULT_REQUEST frames
    fault: none
    fault_percent: 100.0
    fault_seed: 1
    accept_fault_requests: true
    # --- run time
    reconnect_initial_s: 0.05
    reconnect_max_s: 1.0
    realtime_priority: 20       # SCHED_FIFO (root; else normal scheduling, noted in the log): the real
                                # module has its own processor, its 10 ms cycle does not suffer
                                # from the bench computer's load (2 cores shared by ~7 processes)
    report_period_s: 0.0
