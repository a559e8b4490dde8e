# `airbrake bench --bench can`: the valve behind CAN. can_bridge replaces plant_sim on the
# ROS side; behind it valve_emulator runs the same plant as the I/O module would (hardware
# in the loop on one machine), over a loopback socketcand hub the bench starts. Realtime
# only (the valve keeps its own clock). Read by airbrake_ros.runner.can_bench.
# For the real valve: copy this file, set start_can_hub and start_valve_emulator to false
# and give can_bridge the bench's bus (interface: socketcan, channel: can0).
airbrake_bench:
  ros__parameters:
    valve: can
    params_files: [can_bridge.yaml, valve_emulator.yaml, controllers_can.yaml]  # relative to config/, before the user's files; controllers_can.yaml: the command delay the controllers predict with
    start_can_hub: true         # python -m airbrake_ros.cli.can_hub on 127.0.0.1
    hub_port: 0                 # 0: any free port, passed to bridge and emulator as `port`
    hub_rt_priority: 20         # SCHED_FIFO (root; else normal, with a note in the log): the bus
                                # and the I/O module have their own hardware on a real bench, so
                                # their timing must not depend on this computer's load
    start_valve_emulator: true
    dds_transport: udp_loopback   # every node of this bench: UDP on 127.0.0.1, no shared memory
                                # (Fast DDS's shared-memory port check stalls publishes 333 ms, doc/can.md)
    bridge_transport: socketcand  # or slcan: the bridge through python-can's slcan interface on a
                                # pseudo-terminal the hub serves as a USB-CAN adapter (logs/slcan0)
