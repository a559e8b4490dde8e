"""Each node's health on ``/diagnostics``: one ``DiagnosticStatus`` per component."""

from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from airbrake_ros.interface import topics
from airbrake_ros.ros.qos import DIAGNOSTICS_QOS

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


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
