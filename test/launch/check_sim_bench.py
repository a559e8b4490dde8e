"""launch_testing: sim_bench.launch.py (PID, lockstep: whatever the machine's load, in a
namespace) brings up the simulated bench, the chamber pressure follows the paper's steps,
and Ctrl-C (the SIGINT launch sends at the end) ends every process cleanly."""
import os
import sys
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


def generate_test_description():
    launch_file = os.path.join(get_package_share_directory("airbrake_ros"), "launch",
                               "sim_bench.launch.py")
    return launch.LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(launch_file),
                                 launch_arguments={"namespace": NAMESPACE,
                                                   "controller": "pid",
                                                   "clock": "lockstep"}.items()),
        launch_testing.actions.ReadyToTest()])


class TestLoop(unittest.TestCase):
    def test_chamber_pressure_tracks_the_reference(self):
        assert_tracks(self)


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):
    def test_every_process_ended_cleanly_on_sigint(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
