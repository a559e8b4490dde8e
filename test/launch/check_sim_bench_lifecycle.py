"""launch_testing: sim_bench.launch.py with ``lifecycle:=launch`` and the GS-MPC (the
estimator and MPC pair): the managed nodes start unconfigured and only the launch's
lifecycle sequence configures and activates them, so the loop tracks only if it did;
at the end every managed node reports ``active`` through its standard ``get_state``
service, and Ctrl-C ends every process cleanly.
"""
import os
import sys
import tempfile
import unittest

import launch
import launch_testing
import launch_testing.actions
import launch_testing.asserts
import rclpy
from ament_index_python.packages import get_package_share_directory
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from lifecycle_msgs.srv import GetState

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from loop_watch import NAMESPACE, assert_tracks  # noqa: E402

MANAGED = ("plant_sim", "kalman_estimator", "gs_mpc")
LONG_HOLD = """reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold]
    segment_values_gauge_bar: [0.0,  2.0]
    segment_durations_s:      [0.3,  600.0]
"""


def generate_test_description():
    overrides = os.path.join(tempfile.mkdtemp(prefix="check_lifecycle_"), "long_hold.yaml")
    with open(overrides, "w", encoding="utf-8") as stream:
        stream.write(LONG_HOLD)
    launch_file = os.path.join(get_package_share_directory("airbrake_ros"), "launch",
                               "sim_bench.launch.py")
    return launch.LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(launch_file),
                                 launch_arguments={"namespace": NAMESPACE,
                                                   "controller": "gs_mpc",
                                                   "clock": "lockstep",
                                                   "lifecycle": "launch",
                                                   "params_file": overrides}.items()),
        launch_testing.actions.ReadyToTest()])


def lifecycle_states(timeout_s: float = 20.0) -> dict:
    """``get_state`` of every managed node of the bench."""
    from rclpy.executors import SingleThreadedExecutor
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    node = rclpy.create_node("lifecycle_check", namespace=NAMESPACE, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    states = {}
    try:
        for name in MANAGED:
            client = node.create_client(GetState, f"{NAMESPACE}/{name}/get_state")
            if not client.wait_for_service(timeout_sec=timeout_s):
                states[name] = "no get_state service"
                continue
            future = client.call_async(GetState.Request())
            executor.spin_until_future_complete(future, timeout_sec=timeout_s)
            states[name] = future.result().current_state.label if future.done() \
                else "no answer"
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return states


class TestLoop(unittest.TestCase):
    def test_the_launch_activates_the_pair_and_the_loop_tracks(self):
        assert_tracks(self, timeout_s=120.0)
        self.assertEqual(lifecycle_states(), {name: "active" for name in MANAGED})


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):
    def test_every_process_ended_cleanly_on_sigint(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
