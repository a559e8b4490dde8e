"""The simulated bench: plant_sim, the controller's nodes, reference_generator.

The process set of ``airbrake bench --bench sim`` (the same executables and --ros-args),
except that no session calls the bench's services: the valve side starts armed with the
controller as its command owner and the scenario starts by itself. ``bag:=DIR`` records.

    ros2 launch airbrake_ros sim_bench.launch.py controller:=gs_mpc scenario:=step_4bar
    ros2 launch airbrake_ros sim_bench.launch.py namespace:=/bench2 domain_id:=7 \\
        params_file:=my_overrides.yaml clock:=lockstep bag:=bags/run1
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_actions import bench_description  # noqa: E402


def generate_launch_description():
    return bench_description("sim")
