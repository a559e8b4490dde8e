"""The CAN bench: can_bridge in the place of plant_sim, valve_emulator behind it on a
loopback CAN bus (the socketcand hub on 127.0.0.1:can_port), the controller's nodes,
reference_generator; realtime (the valve keeps its own clock).

The process set of ``airbrake bench --bench can`` (config/bench_can.yaml), except that
the hub listens on a fixed port and no session calls the bench's services: the valve
side starts armed with the controller as its command owner, the scenario by itself.

    ros2 launch airbrake_ros can_bench.launch.py controller:=pid scenario:=step_4bar
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_actions import bench_description  # noqa: E402


def generate_launch_description():
    return bench_description("can")
