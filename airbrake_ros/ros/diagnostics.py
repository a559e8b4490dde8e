"""Each node's health on ``/diagnostics``: one ``DiagnosticStatus`` per component.

Nodes publish every ``diagnostics_period_s`` and, through :meth:`Diagnostics.changed`, at
once when a component's level changes (a fault is not left for the next period).
"""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from airbrake_ros.interface import topics
from airbrake_ros.ros.qos import DIAGNOSTICS_QOS

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def level_value(level) -> int:
    """A ``DiagnosticStatus.level`` as an int (rclpy gives the byte field as ``bytes``)."""
    return level[0] if isinstance(level, (bytes, bytearray)) else int(level)


class Diagnostics:
    """Publishes one DiagnosticStatus per component of a node on ``/diagnostics``."""

    def __init__(self, node: Node, hardware_id: str = "airbrake_bench"):
        self._node = node
        self._hardware_id = hardware_id
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, DIAGNOSTICS_QOS)
        self._levels: dict[str, int] = {}    # component -> level last published

    def changed(self, component: str, level: int) -> bool:
        """Whether ``level`` differs from the level last published for ``component``
        (the caller then publishes at once)."""
        return self._levels.get(component) != level_value(level)

    def publish(self, statuses: list[tuple[str, int, str, dict]]) -> None:
        """``statuses``: (component, level, message, key-values) tuples."""
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        for component, level, message, values in statuses:
            self._levels[component] = level_value(level)
            msg.status.append(DiagnosticStatus(
                level=level, name=f"{self._node.get_name()}: {component}",
                message=message, hardware_id=self._hardware_id,
                values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()]))
        self._pub.publish(msg)
