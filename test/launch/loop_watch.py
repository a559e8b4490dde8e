"""What the launch checks watch: the bench's pressure and reference, in its namespace.

Used by the ``check_*.py`` files here, which are launch_testing test files run by the
``launch_test`` command (test/test_launch_files.py), not pytest modules.
"""
import math
import os
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import FluidPressure

from airbrake_ros.interface import topics
from airbrake_ros.ros.qos import CONTROL_QOS

ATMOSPHERE_PA = 101325.0
NAMESPACE = os.environ.get("AIRBRAKE_LAUNCH_NAMESPACE", "/launch_check")


class LoopWatch:
    """Chamber pressure and reference samples (gauge bar) of the bench in ``namespace``."""

    def __init__(self, namespace: str = NAMESPACE):
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("launch_check", namespace=namespace,
                                      context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.pressure_bar: list[float] = []
        self.reference_bar = math.nan
        self.tracked = 0      # consecutive samples within the band of a reference > 0
        self.node.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE,
                                      self._on_pressure, CONTROL_QOS)
        self.node.create_subscription(FluidPressure, topics.REFERENCE_PRESSURE,
                                      self._on_reference, CONTROL_QOS)
        self.band_bar = 0.15

    def _on_reference(self, msg):
        self.reference_bar = (msg.fluid_pressure - ATMOSPHERE_PA) / 1e5

    def _on_pressure(self, msg):
        p = (msg.fluid_pressure - ATMOSPHERE_PA) / 1e5
        self.pressure_bar.append(p)
        if self.reference_bar >= 1.0 and abs(p - self.reference_bar) <= self.band_bar:
            self.tracked += 1
        else:
            self.tracked = 0

    def spin_until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def assert_tracks(case, samples: int = 20, timeout_s: float = 90.0, band_bar: float = 0.15):
    """The chamber pressure stays within ``band_bar`` of a reference of at least 1 bar for
    ``samples`` samples in a row."""
    watch = LoopWatch()
    watch.band_bar = band_bar
    try:
        ok = watch.spin_until(lambda: watch.tracked >= samples, timeout_s)
        last = [round(p, 3) for p in watch.pressure_bar[-5:]]
        case.assertTrue(ok, f"no tracking within {timeout_s} s: {len(watch.pressure_bar)} "
                            f"samples, last {last}, reference {watch.reference_bar}")
    finally:
        watch.close()
