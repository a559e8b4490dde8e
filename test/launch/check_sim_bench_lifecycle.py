"""launch_testing: sim_bench.launch.py with ``lifecycle:=launch`` and the GS-MPC (the
estimator and MPC pair): the managed nodes start unconfigured and only the launch's
lifecycle sequence configures and activates them, so the loop tracks only if it did;
at the end every managed node reports ``active`` through its standard ``get_state``
service, and Ctrl-C ends every process cleanly.
"""
import os
import sys
import unittest

import launch_testing
import launch_testing.asserts
import rclpy
from lifecycle_msgs.srv import GetState

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from loop_watch import (  # noqa: E402
    NAMESPACE,
    assert_tracks,
    bench_test_description,
    long_hold_file,
)

MANAGED = ("plant_sim", "kalman_estimator", "gs_mpc")


def generate_test_description():
    return bench_test_description("sim_bench.launch.py", controller="gs_mpc",
                                  clock="lockstep", lifecycle="launch",
                                  params_file=long_hold_file())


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
