"""What a valve side publishes: the one definition shared by ``plant_sim`` and
``can_bridge``, so that estimators, controllers and the recorder cannot tell them apart."""

from __future__ import annotations

from airbrake_msgs.msg import ValveState
from rclpy.node import Node
from rclpy.publisher import Publisher
from sensor_msgs.msg import FluidPressure

from airbrake_ros.interface import topics
from airbrake_ros.ros.qos import CONTROL_QOS


def create_valve_side_publishers(node: Node) -> tuple[Publisher, Publisher, Publisher]:
    """(chamber pressure, supply pressure, valve state) publishers of a valve side."""
    return (node.create_publisher(FluidPressure, topics.CHAMBER_PRESSURE, CONTROL_QOS),
            node.create_publisher(FluidPressure, topics.SUPPLY_PRESSURE, CONTROL_QOS),
            node.create_publisher(ValveState, topics.VALVE_STATE, CONTROL_QOS))
