"""The python-can side of the bench, without rclpy: ``bus`` (bus settings, opening a
python-can bus, the one-line reasons of its failures), ``protocol`` (the valve's protocol
from the shipped DBC), ``bridge_engine`` (the ROS-free I/O of the ``can_bridge`` node:
receive thread, supervision, safe state), ``socketcand_hub`` and ``slcan_port`` (the
loopback CAN bus of a bench without SocketCAN, and the USB-CAN adapter it can play) and
``valve_emulator`` (the valve's CAN I/O module, emulated, a process of its own).

May import ``system`` and ``core`` (the frame codec and link supervision are
``core.can``); never rclpy.
"""
