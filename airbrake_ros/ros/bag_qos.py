"""rclpy QoS profiles for recording and playing bags, from rosbag2's stored form.

:mod:`airbrake_ros.bag.qos` reads and writes the offered QoS profiles as rosbag2 stores
them and decides, as rosbag2 does, what a recorder subscribes with and what a player
offers; this module turns those decisions into ``rclpy.qos.QoSProfile`` objects and asks
the graph for the offers of a topic.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from airbrake_ros.bag import qos as bag_qos

_ENUMS = {
    "history": HistoryPolicy,
    "reliability": ReliabilityPolicy,
    "durability": DurabilityPolicy,
    "liveliness": LivelinessPolicy,
}


def duration_from_dict(value: Mapping[str, int]) -> Duration:
    """rclpy ``Duration`` of a ``{'sec', 'nsec'}`` mapping (legacy infinities -> infinite)."""
    return Duration(nanoseconds=bag_qos.duration_ns_from_dict(value))


def qos_from_dict(data: Mapping[str, Any]) -> QoSProfile:
    """rclpy ``QoSProfile`` of one rosbag2 mapping (v9 names or v4-8 integers)."""
    norm = bag_qos.qos_to_dict(data)
    policies: dict[str, Any] = {}
    for kind, enum in _ENUMS.items():
        try:
            policies[kind] = enum(bag_qos.policy_number(kind, norm[kind]))
        except ValueError:  # e.g. liveliness manual_by_node, gone from rclpy
            policies[kind] = enum(bag_qos.UNKNOWN_POLICY[kind])
    durations = {key: Duration(nanoseconds=bag_qos.duration_ns_from_dict(norm[key], key))
                 for key in bag_qos.DURATIONS}
    return QoSProfile(depth=norm["depth"], **policies, **durations,
                      avoid_ros_namespace_conventions=norm["avoid_ros_namespace_conventions"])


def qos_profiles_from_yaml(data: str | Sequence[Any] | None) -> list[QoSProfile]:
    """rclpy ``QoSProfile`` objects from channel-metadata text or a metadata.yaml list."""
    return [qos_from_dict(d) for d in bag_qos.parse_qos_profiles(data)]


def offered_qos_profiles(node: Node, topic: str) -> list[QoSProfile]:
    """QoS profiles offered by the current publishers of ``topic`` (what rosbag2 records)."""
    return [info.qos_profile for info in node.get_publishers_info_by_topic(topic)]


def subscription_qos_for_offers(profiles: Sequence[Any], depth: int = 10) -> QoSProfile:
    """A recorder's keep-last ``depth`` subscription that matches all the given offers
    (:func:`airbrake_ros.bag.qos.subscription_policies_for_offers`)."""
    chosen = bag_qos.subscription_policies_for_offers(profiles)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy(bag_qos.policy_number("reliability",
                                                            chosen["reliability"])),
        durability=DurabilityPolicy(bag_qos.policy_number("durability",
                                                          chosen["durability"])))


def playback_qos_for_offers(profiles: str | Sequence[Any] | None,
                            depth: int = 10) -> QoSProfile:
    """A player's publisher QoS for recorded offers: the recorded profile with keep-last
    ``depth`` history (:func:`airbrake_ros.bag.qos.playback_profile_for_offers`), or the
    default profile (reliable, volatile, keep-last ``depth``) when the offers disagree."""
    chosen = bag_qos.playback_profile_for_offers(profiles)
    if chosen is None:
        return QoSProfile(depth=depth)
    profile = qos_from_dict(chosen)
    profile.history = HistoryPolicy.KEEP_LAST
    profile.depth = depth
    return profile
