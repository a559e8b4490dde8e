"""launch_testing: identification.launch.py (2.5 bar, in a namespace) brings up plant_sim in
lockstep with prbs_exciter, the loop holds the operating point under the PRBS, and Ctrl-C
(the SIGINT launch sends at the end) ends every process cleanly."""
import os
import sys
import unittest

import launch_testing
import launch_testing.asserts

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from loop_watch import LoopWatch, bench_test_description  # noqa: E402

POINT_BAR = 2.5


def generate_test_description():
    # the PRBS magnitude of the shipped model
    return bench_test_description("identification.launch.py", point_bar=str(POINT_BAR),
                                  prbs_magnitude="0.3")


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
