# can_bridge (airbrake_ros.nodes.can_bridge): the valve behind CAN, on the topics of
# plant_sim. Protocol: config/airbrake_valve.dbc, doc/can.md. Every key is a parameter of
# the node (BridgeSettings, CanBusSettings, LinkParameters, ValveDriverParameters).
can_bridge:
  ros__parameters:
    # --- the bus (python-can)
    interface: socketcand       # here: the loopback hub the bench starts; a real bench: socketcan
    channel: can0               # socketcand/socketcan interface name (slcan: the serial device)
    host: 127.0.0.1             # socketcand server: loopback only on these machines
    port: 29536                 # socketcand's default port; `airbrake bench --bench can` passes the hub's port
    bitrate: 250000             # J1939: 250 kbit/s (only used by interfaces that set it, e.g. slcan)
    send_timeout_s: 0.005       # half a control period: a full transmit buffer is a counted failure, never a stall (socketcand: TCP writes bounded by 10x this)
    connect_timeout_s: 0.2      # TCP probe before python-can's socketcand client (which would spin 10 s on a refused port)
    dbc_file: ""                # empty: config/airbrake_valve.dbc
    # --- supervision of the link (airbrake_ros.core.can.link)
    status_timeout_s: 0.025     # status every 10 ms: one lost frame plus 5 ms of jitter; fault + safe state 15 ms after the first missing frame, within 3 control periods (30 ms)
    bad_frame_limit: 2          # two consecutive bad status frames (the two of one period) make a fault at once
    recovery_frames: 3          # three consecutive valid status frames (15 ms) before the controller is trusted again
    max_counter_delta: 3        # alive counter may skip 2 frames (as the time-out allows), more is a jump
    safe_command_period_s: 0.01 # the safe state is sent at the control rate while it is due
    reconnect_initial_s: 0.1    # reconnect back-off: 0.1, 0.2, 0.4 ... 2 s
    reconnect_max_s: 2.0
    tx_failure_limit: 5         # 5 failed sends in a row (50 ms of commands) close and reopen the connection
    # --- safe state (same meaning as plant_sim's valve driver)
    safe_state: hold            # the module's holding loop keeps the chamber pressure it had when the hold began (vent: release)
    command_timeout_s: 0.1      # no controller command for 10 periods: the bridge sends the safe state itself
    # --- the valve side's protection (doc/safety.md), as plant_sim's
    arm_at_start: false         # forward nothing (hold frames) until /brake/valve/arm
    command_owner: ""           # none until /brake/valve/switch_owner (airbrake bench names its controller)
    max_command_age_s: 0.1      # a command answering a sample older than 10 periods (the watchdog) is stale
    emergency_stop_state: vent  # vent frames at once and every 10 ms until /brake/valve/reset
    max_chamber_pressure_gauge_pa: 6.0e+05  # envelope, judged on every pressure frame, latched here
    max_supply_fraction: 1.0
    envelope_hysteresis_pa: 2.0e+04
    over_pressure_latch: true
    # --- ROS side
    pressure_variance_pa2: 208.33  # (50 Pa resolution)^2 / 12
    atmospheric_pressure_pa: 101325.0
    publish_vehicle_brakes: true   # PGN 65274 -> /vehicle/brake_application_pressure when an ECU sends it
    diagnostics_period_s: 1.0      # and at every change of the link state
    # dds_transport: udp_loopback  # default (else AIRBRAKE_DDS_TRANSPORT, which the CAN bench sets from its
    #                              # dds_transport): Fast DDS + LOCALHOST: UDP on 127.0.0.1, no shared memory
    #                              # (its port check stalled publishes 333 ms, doc/can.md); rmw_default: both
