"""launch_testing: can_bench.launch.py (PID, in a namespace, the loopback CAN hub on the
port AIRBRAKE_LAUNCH_CAN_PORT) brings up the CAN bench, the chamber pressure follows the
paper's steps through can_bridge and valve_emulator, and Ctrl-C (the SIGINT launch sends
at the end) ends every process, the hub included, cleanly."""
import os
import sys
import unittest

import launch_testing
import launch_testing.asserts

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from loop_watch import assert_tracks, bench_test_description  # noqa: E402


def generate_test_description():
    return bench_test_description("can_bench.launch.py", controller="pid",
                                  can_port=os.environ.get("AIRBRAKE_LAUNCH_CAN_PORT",
                                                          "29536"))


class TestLoop(unittest.TestCase):
    def test_chamber_pressure_tracks_the_reference(self):
        # realtime through CAN on two shared cores: a looser band, more time
        assert_tracks(self, samples=10, timeout_s=120.0, band_bar=0.25)


@launch_testing.post_shutdown_test()
class TestShutdown(unittest.TestCase):
    def test_every_process_ended_cleanly_on_sigint(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
