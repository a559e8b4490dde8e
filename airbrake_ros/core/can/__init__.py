"""The valve's CAN protocol and the bridge's supervision of it, without a bus or ROS:
``codec`` (CRC-8, alive counter, J1939 identifiers, encoding and checked decoding of the
frames of a DBC file given by path) and ``link`` (the state machine that decides between
forwarding the controller's commands and the safe state). Imports only ``core``; opening
a bus and finding the shipped DBC are ``airbrake_ros.can``.
"""
