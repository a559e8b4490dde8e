"""What the launch checks watch: the bench's pressure and reference, in its namespace.

Used by the ``check_*.py`` files here, which are launch_testing test files run by the
``launch_test`` command (test/test_launch_files.py), not pytest modules.
"""
import math
import os
import tempfile
import time

import launch_testing.actions
import rclpy
from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import FluidPressure

from airbrake_ros.interface import topics
from airbrake_ros.ros.qos import CONTROL_QOS

ATMOSPHERE_PA = 101325.0
NAMESPACE = os.environ.get("AIRBRAKE_LAUNCH_NAMESPACE", "/launch_check")

#: A scenario given with ``params_file:=`` (the launch argument a user overrides a scenario
#: with): a long 2 bar hold. Lockstep runs as fast as the machine, and on a quiet one the
#: paper's 9.5 s of steps were over before the watching node had discovered the bench,
#: which then saw only the final 0 bar.
LONG_HOLD = """reference_generator:
  ros__parameters:
    initial_value_gauge_bar: 0.0
    segment_kinds:            [hold, hold]
    segment_values_gauge_bar: [0.0,  2.0]
    segment_durations_s:      [0.3,  600.0]
"""


def long_hold_file() -> str:
    """A parameter file with :data:`LONG_HOLD`, in a directory of its own."""
    path = os.path.join(tempfile.mkdtemp(prefix="launch_check_"), "long_hold.yaml")
    with open(path, "w", encoding="utf-8") as stream:
        stream.write(LONG_HOLD)
    return path


def bench_test_description(launch_file: str, **arguments) -> LaunchDescription:
    """The test description of one of this package's launch files, in :data:`NAMESPACE`,
    with ``arguments`` (launch arguments)."""
    path = os.path.join(get_package_share_directory("airbrake_ros"), "launch", launch_file)
    return LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(path),
                                 launch_arguments={"namespace": NAMESPACE,
                                                   **arguments}.items()),
        launch_testing.actions.ReadyToTest()])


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
