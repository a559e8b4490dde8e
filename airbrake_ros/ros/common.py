"""What every airbrake_ros node shares: QoS, stamps, diagnostics, main().

Topic names live in :mod:`airbrake_ros.interface.topics`.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Callable

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from airbrake_ros.core.parameters import ParameterError
from airbrake_ros.interface import topics


# Every sample and command matters (lockstep advances on them): reliable, volatile,
# a queue deep enough for a 1 kHz burst while a subscriber is busy.
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def to_time_msg(t_ns: int) -> Time:
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def create_valve_side_publishers(node: Node):
    """(chamber pressure, supply pressure, valve state) publishers of a valve side.

    The one definition of what the valve side publishes, shared by ``plant_sim`` and
    ``can_bridge`` so that estimators, controllers and the recorder cannot tell them apart.
    """
    from airbrake_msgs.msg import ValveState
    from sensor_msgs.msg import FluidPressure
    return (node.create_publisher(FluidPressure, topics.CHAMBER_PRESSURE, CONTROL_QOS),
            node.create_publisher(FluidPressure, topics.SUPPLY_PRESSURE, CONTROL_QOS),
            node.create_publisher(ValveState, topics.VALVE_STATE, CONTROL_QOS))


def steady_clock():
    """A monotonic wall clock for timers that must run whatever ``use_sim_time`` says."""
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


class Diagnostics:
    """Publishes one DiagnosticStatus per component of a node on ``/diagnostics``."""

    def __init__(self, node: Node, hardware_id: str = "airbrake_bench"):
        self._node = node
        self._hardware_id = hardware_id
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS_QOS)

    def publish(self, statuses: list[tuple[str, int, str, dict]]) -> None:
        """``statuses``: (component, level, message, key-values) tuples."""
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        for component, level, message, values in statuses:
            msg.status.append(DiagnosticStatus(
                level=level, name=f"{self._node.get_name()}: {component}",
                message=message, hardware_id=self._hardware_id,
                values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()]))
        self._pub.publish(msg)


def make_executor(node: Node):
    """A SingleThreadedExecutor; ``AIRBRAKE_EXECUTOR=events`` selects the EventsExecutor.

    The EventsExecutor has lower latency and CPU use (shared notes; bench/
    bench_realtime_loop.py), but in rclpy 7.1.x its ``spin()`` keeps a core at 100 % and
    ignores SIGINT (with or without timers), so :func:`run` drives it with ``spin_once``;
    it is experimental and rejects subscription callbacks that take the message info, so
    it is not the default.
    """
    executor = None
    if os.environ.get("AIRBRAKE_EXECUTOR", "single") == "events":
        from rclpy.experimental import EventsExecutor
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    return executor


def run(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Create the node, spin until shutdown (SIGINT/SIGTERM), clean up; the exit code.

    A bad parameter ends the process with code 2 and one line that names the parameter and
    the accepted range, not a traceback.
    """
    from airbrake_ros.ros import dds_transport
    dds_transport.configure()   # before rclpy.init (AIRBRAKE_DDS_TRANSPORT, doc/can.md)
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    code = 0
    try:
        node = node_factory()
        executor = make_executor(node)
        if isinstance(executor, SingleThreadedExecutor):
            executor.spin()
        else:
            # rclpy 7.1's EventsExecutor.spin() keeps a core busy and never returns on
            # SIGINT; spin_once with a timeout blocks in the events queue and sees the
            # shutdown.
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # SIGINT shuts the context down under the executor; a message being taken at that
        # instant fails to convert (rclpy 7.1), sometimes before the context reports the
        # shutdown. After a shutdown that is not an error: give it a moment to show.
        deadline = time.monotonic() + 1.0
        while rclpy.ok() and time.monotonic() < deadline:
            time.sleep(0.01)
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
