"""``live_view``: the bench's topics, live, in Foxglove (the Foxglove WebSocket protocol).

A Foxglove SDK WebSocket server on 127.0.0.1 only (the bench's network stays closed;
another machine reaches it through an SSH tunnel), fed by raw subscriptions: every
message goes out as the CDR bytes it came in, on a channel named by its resolved ROS
name with its ``ros2msg`` schema, exactly as a bag holds it -- so the layout shipped in
``config/foxglove/airbrake_bench.json`` opens the live bench and its bags alike
(:mod:`airbrake_ros.system.live_layout`). Topics are found as they appear in the graph
(every ``discovery_period_s``); by default the bench's in the node's namespace.

    live_view --ros-args -p port:=8765 -r __ns:=/bench2     # or: airbrake live
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from rclpy.node import Node

from airbrake_ros.bag.msgdef import import_message_type, message_definition
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.interface import topics
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.bag_qos import offered_qos_profiles, subscription_qos_for_offers
from airbrake_ros.ros.executor import run

HOST = "127.0.0.1"   # loopback only, not a parameter

#: What the view shows by default: the recorded topics, the estimate, the valve side's
#: owner and arming, diagnostics.
SHOWN = topics.RECORDED + (topics.STATE_ESTIMATE, topics.VALVE_OWNER, topics.DIAGNOSTICS)


@dataclass(frozen=True)
class LiveViewSettings(ParameterSet):
    port: int = param(8765, "TCP port of the Foxglove WebSocket server on 127.0.0.1 "
                      "(0: any free port, logged)", low=0, high=65535)
    topics: list = param(list(SHOWN), "topics served (relative names resolve in the "
                         "node's namespace)", item=str)
    discovery_period_s: float = param(0.5, "period of the scan for new topics", low=0.05,
                                      high=60.0)


class LiveViewNode(Node):
    def __init__(self):
        super().__init__("live_view")
        import foxglove  # the SDK in this process only

        self._foxglove = foxglove
        self.settings: LiveViewSettings = ros_params.declare(self, LiveViewSettings)
        ros_params.reject_unknown_overrides(self)
        self._wanted = {self.resolve_topic_name(t) for t in self.settings.topics}
        try:
            self.server = foxglove.start_server(name="airbrake bench", host=HOST,
                                                port=self.settings.port)
        except Exception as exc:   # the SDK raises its own error types
            raise ParameterError("port", f"cannot serve on {HOST}:{self.settings.port}: "
                                 f"{exc}") from None
        self._live_channels: dict[str, object] = {}
        self._served: dict[str, object] = {}
        self.forwarded = 0
        self.create_timer(self.settings.discovery_period_s, self._discover)
        self._discover()
        self.get_logger().info(f"Foxglove WebSocket on ws://{HOST}:{self.server.port}: "
                               f"{len(self._wanted)} topics")

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic not in self._wanted or topic in self._served or len(types) != 1:
                continue
            offered = offered_qos_profiles(self, topic)
            if not offered:
                continue   # no publisher yet: its QoS decides the subscription's
            type_name = types[0]
            try:
                schema = message_definition(type_name)
                msg_type = import_message_type(type_name)
            except (LookupError, ValueError, ImportError) as exc:
                self.get_logger().error(f"not serving {topic}: {exc}",
                                        throttle_duration_sec=10.0)
                continue
            channel = self._foxglove.Channel(
                topic, message_encoding="cdr", schema=self._foxglove.Schema(
                    name=type_name, encoding="ros2msg", data=schema.encode()))
            self._live_channels[topic] = channel
            self._served[topic] = self.create_subscription(
                msg_type, topic, self._forwarder(channel),
                subscription_qos_for_offers(offered, depth=100), raw=True)

    def _forwarder(self, channel):
        def forward(data: bytes) -> None:
            channel.log(bytes(data), log_time=time.time_ns())
            self.forwarded += 1
        return forward

    def close(self) -> None:
        self.server.stop()


def main(args=None) -> int:
    return run(LiveViewNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
