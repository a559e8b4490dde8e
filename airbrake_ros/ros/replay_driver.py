"""The ROS side of a replay: one node that publishes recorded inputs and collects outputs.

:mod:`airbrake_ros.runner.replay` decides what to send and when (the plan of
:mod:`airbrake_ros.analysis.replay`); this node only talks to the graph: which topics the
replayed nodes publish and subscribe to, publishers that offer the recorded QoS again,
raw subscriptions whose bytes go to a callback, ``/clock`` in lockstep.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from airbrake_ros.bag.msgdef import import_message_type
from airbrake_ros.interface import topics
from airbrake_ros.ros import stamps
from airbrake_ros.ros.bag_qos import playback_qos_for_offers
from airbrake_ros.ros.qos import CLOCK_QOS

#: Outputs are collected reliably with a queue deep enough for the bursts that arrive
#: while the driver is publishing a step.
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
INPUT_DEPTH = 1000

Graph = dict[str, dict[str, set[str]]]   # topic -> {"pub": nodes, "sub": nodes}


class ReplayDriver:
    """A node of its own context named ``name``; :meth:`close` ends both."""

    def __init__(self, name: str = "airbrake_replay"):
        self.name = name
        self._context = Context()
        rclpy.init(args=[], context=self._context)
        self.node = rclpy.create_node(name, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._inputs: dict = {}
        self._outputs: list = []
        self._clock = None

    # --- the graph ----------------------------------------------------------------
    def other_nodes(self) -> set[str]:
        return {n for n, _ns in self.node.get_node_names_and_namespaces()} - {self.name}

    def graph(self, candidates: Iterable[str]) -> Graph:
        """Per topic, the other nodes publishing / subscribing to it (topics they use)."""
        out: Graph = {}
        for topic in candidates:
            pubs = {i.node_name for i in self.node.get_publishers_info_by_topic(topic)
                    if i.node_name != self.name}
            subs = {i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)
                    if i.node_name != self.name}
            if pubs or subs:
                out[topic] = {"pub": pubs, "sub": subs}
        return out

    # --- topics -------------------------------------------------------------------
    def add_input(self, topic: str, type_name: str, recorded_qos) -> None:
        """A publisher of ``topic`` offering the QoS its publishers offered when recorded.

        Raises LookupError or ValueError when the message type is not installed.
        """
        msg_type = import_message_type(type_name)
        self._inputs[topic] = self.node.create_publisher(
            msg_type, topic, playback_qos_for_offers(recorded_qos, depth=INPUT_DEPTH))

    def add_output(self, topic: str, type_name: str,
                   on_message: Callable[[bytes], None]) -> None:
        """A raw subscription of ``topic``; ``on_message`` gets the CDR bytes.

        Raises LookupError or ValueError when the message type is not installed.
        """
        msg_type = import_message_type(type_name)
        self._outputs.append(self.node.create_subscription(
            msg_type, topic, on_message, OUTPUT_QOS, raw=True))

    def add_clock(self) -> None:
        self._clock = self.node.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)

    def matched(self, subscribers: dict[str, int]) -> bool:
        """Every input has ``subscribers[topic]`` subscribers, every output a publisher,
        ``/clock`` (if any) a subscriber."""
        inputs = all(p.get_subscription_count() >= subscribers.get(t, 0)
                     for t, p in self._inputs.items())
        outputs = all(s.get_publisher_count() >= 1 for s in self._outputs)
        clock = self._clock is None or self._clock.get_subscription_count() >= 1
        return inputs and outputs and clock

    # --- sending and spinning -------------------------------------------------------
    def publish(self, topic: str, data: bytes) -> None:
        self._inputs[topic].publish(data)

    def publish_clock(self, stamp_ns: int) -> None:
        if self._clock is not None:
            self._clock.publish(Clock(clock=stamps.to_time_msg(stamp_ns)))

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float,
                   check: Callable[[], None] = lambda: None) -> bool:
        """Spin until ``predicate()``; False after ``timeout_s``. ``check()`` runs between
        spins (it raises when a replayed node has died)."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            check()
            if time.monotonic() > deadline:
                return False
            self._executor.spin_once(timeout_sec=0.005)
        return True

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)
