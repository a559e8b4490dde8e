"""launch_testing: sim_bench.launch.py (PID, lockstep: whatever the machine's load, in a
namespace) brings up the simulated bench, the chamber pressure follows the reference,
and Ctrl-C (the SIGINT launch sends at the end) ends every process cleanly.

The scenario is a long 2 bar hold given with ``params_file:=`` (the launch argument a
user overrides a scenario with): lockstep runs as fast as the machine, and on a quiet
one the paper's 9.5 s of steps were over before the watching node had discovered the
bench, which then saw only the final 0 bar.
"""
import os
import sys
import tempfile
import unittest

import launch
import launch_testing
import launch_testing.actions
import launch_testing.asserts
from ament_index_python.packages import get_package_share_directory
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from loop_watch import NAMESPACE, assert_tracks  # noqa: E402


LONG_HOLD = """reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold]
    segment_values_gauge_bar: [0.0,  2.0]
    segment_durations_s:      [0.3,  600.0]
"""


def generate_test_description():
    overrides = os.path.join(tempfile.mkdtemp(prefix="check_sim_bench_"), "long_hold.yaml")
    with open(overrides, "w", encoding="utf-8") as stream:
        stream.write(LONG_HOLD)
    launch_file = os.path.join(get_package_share_directory("airbrake_ros"), "launch",
                               "sim_bench.launch.py")
    return launch.LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(launch_file),
                                 launch_arguments={"namespace": NAMESPACE,
                                                   "controller": "pid",
                                                   "clock": "lockstep",
                                                   "params_file": overrides}.items()),
        launch_testing.actions.ReadyToTest()])


class TestLoop(unittest.TestCase):
    def test_chamber_pressure_tracks_the_reference(self):
        assert_tracks(self)


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):
    def test_every_process_ended_cleanly_on_sigint(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
