"""launch_testing: identification.launch.py (2.5 bar, in a namespace) brings up plant_sim in
lockstep with prbs_exciter, the loop holds the operating point under the PRBS, and Ctrl-C
(the SIGINT launch sends at the end) ends every process cleanly."""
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
from loop_watch import NAMESPACE, LoopWatch  # noqa: E402

POINT_BAR = 2.5


def generate_test_description():
    launch_file = os.path.join(get_package_share_directory("airbrake_ros"), "launch",
                               "identification.launch.py")
    return launch.LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(launch_file),
                                 launch_arguments={"namespace": NAMESPACE,
                                                   "point_bar": str(POINT_BAR),
                                                   # the magnitude of the shipped model
                                                   "prbs_magnitude": "0.3"}.items()),
        launch_testing.actions.ReadyToTest()])


class TestLoop(unittest.TestCase):
    def test_the_loop_holds_the_operating_point(self):
        watch = LoopWatch()
        try:
            self.assertTrue(watch.spin_until(lambda: len(watch.pressure_bar) >= 300, 90.0),
                            f"{len(watch.pressure_bar)} samples")
            last = watch.pressure_bar[-200:]
            mean = sum(last) / len(last)
            self.assertLess(abs(mean - POINT_BAR), 0.5, f"mean {mean:.3f} bar")
            self.assertGreater(max(last) - min(last), 0.01, "no excitation")
        finally:
            watch.close()


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):
    def test_every_process_ended_cleanly_on_sigint(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
