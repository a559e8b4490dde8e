"""launch_testing: sim_bench.launch.py (PID, lockstep: whatever the machine's load, in a
namespace) brings up the simulated bench, the chamber pressure follows the reference,
and Ctrl-C (the SIGINT launch sends at the end) ends every process cleanly.

The scenario is a long 2 bar hold given with ``params_file:=`` (loop_watch.LONG_HOLD).
"""
import os
import sys
import unittest

import launch_testing
import launch_testing.asserts

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from loop_watch import assert_tracks, bench_test_description, long_hold_file  # noqa: E402


def generate_test_description():
    return bench_test_description("sim_bench.launch.py", controller="pid", clock="lockstep",
                                  params_file=long_hold_file())


class TestLoop(unittest.TestCase):
    def test_chamber_pressure_tracks_the_reference(self):
        assert_tracks(self)


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):
    def test_every_process_ended_cleanly_on_sigint(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
