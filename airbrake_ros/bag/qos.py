"""QoS profiles in the form rosbag2 (Jazzy, metadata version 9) stores them.

rosbag2 keeps the QoS profiles offered by the publishers of a topic in two places:

* ``metadata.yaml``: ``topic_metadata.offered_qos_profiles`` is a YAML *list* of mappings
  (since metadata version 9; versions 4-8 stored one YAML string with integer policies);
* the MCAP channel metadata: key ``offered_qos_profiles`` holds that same list dumped to
  YAML *text*.

One profile is::

    history: unknown          # system_default | keep_last | keep_all | unknown
    depth: 0
    reliability: reliable     # system_default | reliable | best_effort | unknown | best_available
    durability: volatile      # system_default | transient_local | volatile | unknown
                              # | best_available
    deadline: {sec: 9223372036, nsec: 854775807}
    lifespan: {sec: 9223372036, nsec: 854775807}
    liveliness: automatic     # system_default | automatic | manual_by_node | manual_by_topic
                              # | unknown | best_available
    liveliness_lease_duration: {sec: 9223372036, nsec: 854775807}
    avoid_ros_namespace_conventions: false

Durations are the ``rmw_time_t`` split of the nanosecond value, so an infinite duration
(rclpy ``Duration(nanoseconds=2**63 - 1)``, ``RMW_DURATION_INFINITE``) is ``sec
9223372036, nsec 854775807``: what rosbag2 on Jazzy writes. Bags from Foxy-era Fast DDS
hold ``sec 2147483647, nsec 4294967295`` instead (CycloneDDS/Connext had their own values);
reading maps those back to infinite, as rosbag2 does. ``rosbags`` keeps the numbers as they
are and compares the profiles of ``metadata.yaml`` with those of the MCAP channel
field by field, so the writer derives both from the same dictionaries.

Profiles taken from ``node.get_publishers_info_by_topic()`` report ``history: unknown`` and
``depth: 0`` (DDS does not propagate history); that is what rosbag2 records too.

Everything here is plain data and imports no rclpy: converting *to* the rosbag2 form is
duck-typed (an rclpy ``QoSProfile`` or anything with its attributes), and the rules that
choose a recorder's or a player's QoS (:func:`subscription_policies_for_offers`,
:func:`playback_profile_for_offers`) answer in rosbag2 mappings. Building
``rclpy.qos.QoSProfile`` objects from them is :mod:`airbrake_ros.ros.bag_qos`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import yaml

__all__ = [
    "INFINITE_NS",
    "duration_ns_from_dict",
    "duration_to_dict",
    "playback_profile_for_offers",
    "policy_number",
    "qos_dicts_to_yaml",
    "qos_profiles_to_dicts",
    "qos_profiles_to_yaml",
    "qos_to_dict",
    "parse_qos_profiles",
    "subscription_policies_for_offers",
]

#: ``RMW_DURATION_INFINITE`` in nanoseconds (rclpy prints such a Duration as "Infinite").
INFINITE_NS = 2**63 - 1

_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {
    0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available",
}
_DURABILITY = {
    0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available",
}
_LIVELINESS = {
    0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic",
    4: "unknown", 5: "best_available",
}
_POLICIES = {
    "history": _HISTORY,
    "reliability": _RELIABILITY,
    "durability": _DURABILITY,
    "liveliness": _LIVELINESS,
}
#: The rmw number of each policy's ``unknown``.
UNKNOWN_POLICY = {"history": 3, "reliability": 3, "durability": 3, "liveliness": 4}
#: The policies of a profile (an rmw enumeration each) and its durations.
POLICIES = tuple(_POLICIES)
DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")
_KEYS = (
    "history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
    "liveliness_lease_duration", "avoid_ros_namespace_conventions",
)
# "Infinite" as written by RMW implementations before RMW_DURATION_INFINITE (Foxy):
# Fast DDS {0x7FFFFFFF, 0xFFFFFFFF}, Connext {0x7FFFFFFF, 0x7FFFFFFF}, CycloneDDS INT64_MAX ns.
_LEGACY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


# --------------------------------------------------------------------------- durations
def _nanoseconds(value: Any) -> int:
    if isinstance(value, bool):
        raise TypeError(f"not a duration: {value!r}")
    if isinstance(value, int):
        return value
    ns = getattr(value, "nanoseconds", None)
    if isinstance(ns, int):
        return ns
    raise TypeError(f"not a duration (rclpy Duration or integer nanoseconds): {value!r}")


def duration_to_dict(value: Any) -> dict[str, int]:
    """``{'sec': ..., 'nsec': ...}`` of an rclpy ``Duration`` or of integer nanoseconds."""
    ns = _nanoseconds(value)
    if ns < 0:
        raise ValueError(f"negative QoS duration: {ns} ns")
    ns = min(ns, INFINITE_NS)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def duration_ns_from_dict(value: Any, key: str = "duration") -> int:
    """Nanoseconds of a ``{'sec', 'nsec'}`` mapping (legacy infinities -> infinite);
    ``key`` names it in the error."""
    if not isinstance(value, Mapping) or "sec" not in value or "nsec" not in value:
        raise ValueError(f"QoS '{key}' must be a mapping with 'sec' and 'nsec', got {value!r}")
    sec, nsec = value["sec"], value["nsec"]
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (sec, nsec)):
        raise ValueError(f"QoS '{key}' needs non-negative integers, got {value!r}")
    if (sec, nsec) in _LEGACY_INFINITE:
        return INFINITE_NS
    return min(sec * 1_000_000_000 + nsec, INFINITE_NS)


# --------------------------------------------------------------------------- profiles
def _policy_name(kind: str, value: Any) -> str:
    table = _POLICIES[kind]
    if isinstance(value, str):
        name = value.strip().lower()
        if name in table.values():
            return name
        raise ValueError(
            f"unknown QoS {kind} policy {value!r}; expected one of {sorted(table.values())}"
        )
    try:
        number = int(value)
    except (TypeError, ValueError):
        raise ValueError(f"unknown QoS {kind} policy {value!r}") from None
    return table.get(number, "unknown")


def qos_to_dict(profile: Any) -> dict[str, Any]:
    """rosbag2 (v9) mapping of one profile.

    ``profile`` is an rclpy ``QoSProfile`` (or anything with its attributes) or a mapping
    already in rosbag2 form (v9 names or v4-8 integers), which is validated and normalised.
    """
    if isinstance(profile, Mapping):
        missing = [key for key in _KEYS if key not in profile]
        if missing:
            raise ValueError(f"QoS profile mapping lacks {missing}: {dict(profile)!r}")
        depth = profile["depth"]
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
            raise ValueError(f"QoS depth must be a non-negative integer, got {depth!r}")
        avoid = profile["avoid_ros_namespace_conventions"]
        if not isinstance(avoid, bool):
            raise ValueError(f"QoS avoid_ros_namespace_conventions must be a bool, got {avoid!r}")
        return {
            "history": _policy_name("history", profile["history"]),
            "depth": depth,
            "reliability": _policy_name("reliability", profile["reliability"]),
            "durability": _policy_name("durability", profile["durability"]),
            "deadline": duration_to_dict(duration_ns_from_dict(profile["deadline"], "deadline")),
            "lifespan": duration_to_dict(duration_ns_from_dict(profile["lifespan"], "lifespan")),
            "liveliness": _policy_name("liveliness", profile["liveliness"]),
            "liveliness_lease_duration": duration_to_dict(
                duration_ns_from_dict(
                    profile["liveliness_lease_duration"], "liveliness_lease_duration"
                )
            ),
            "avoid_ros_namespace_conventions": avoid,
        }
    try:
        return {
            "history": _policy_name("history", profile.history),
            "depth": int(profile.depth),
            "reliability": _policy_name("reliability", profile.reliability),
            "durability": _policy_name("durability", profile.durability),
            "deadline": duration_to_dict(profile.deadline),
            "lifespan": duration_to_dict(profile.lifespan),
            "liveliness": _policy_name("liveliness", profile.liveliness),
            "liveliness_lease_duration": duration_to_dict(profile.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
        }
    except AttributeError as exc:
        raise TypeError(f"not a QoS profile: {profile!r} ({exc})") from None


def policy_number(kind: str, name: str) -> int:
    """The rmw number of policy ``name`` (``reliable``, ...) of ``kind`` (``reliability``...)."""
    return {v: k for k, v in _POLICIES[kind].items()}[name]


def parse_qos_profiles(data: str | Sequence[Any] | None) -> list[dict[str, Any]]:
    """Normalised rosbag2 (v9) mappings from YAML text (any rosbag2 version), a list of
    mappings or of ``QoSProfile`` objects. ``''``, ``None`` and ``'[]'`` give ``[]``."""
    if data is None:
        return []
    if isinstance(data, str):
        if not data.strip():
            return []
        try:
            loaded = yaml.safe_load(data)
        except yaml.YAMLError as exc:
            raise ValueError(f"offered_qos_profiles is not valid YAML: {exc}") from None
        if loaded is None:
            return []
        if not isinstance(loaded, list):
            raise ValueError(
                f"offered_qos_profiles must be a YAML list, got {type(loaded).__name__}"
            )
        data = loaded
    if isinstance(data, Mapping) or not isinstance(data, Sequence):
        # A single profile where a list is expected: accept it as a list of one.
        data = [data]
    return [qos_to_dict(item) for item in data]


def qos_profiles_to_dicts(profiles: str | Sequence[Any] | None) -> list[dict[str, Any]]:
    """Alias of :func:`parse_qos_profiles`: the list stored in ``metadata.yaml`` (v9)."""
    return parse_qos_profiles(profiles)


def qos_dicts_to_yaml(dicts: Sequence[Mapping[str, Any]]) -> str:
    """YAML text of already normalised mappings, laid out as rosbag2's yaml-cpp does
    (block style, keys in rosbag2 order, no trailing newline; ``[]`` when empty)."""
    if not dicts:
        return "[]"
    return yaml.safe_dump(
        [dict(d) for d in dicts], sort_keys=False, default_flow_style=False
    ).rstrip("\n")


def qos_profiles_to_yaml(profiles: str | Sequence[Any] | None) -> str:
    """The text rosbag2 stores in the MCAP channel metadata ``offered_qos_profiles``."""
    return qos_dicts_to_yaml(parse_qos_profiles(profiles))


# --------------------------------------------------------------------------- choosing
def subscription_policies_for_offers(profiles: Sequence[Any]) -> dict[str, str]:
    """Reliability and durability of a recorder's subscription that matches every offer.

    Same rule as rosbag2's ``Rosbag2QoS::adapt_request_to_offers``: reliable only if every
    publisher is reliable (or there is none yet), transient-local only if every publisher
    is; deadline, lifespan and liveliness stay at their defaults (compatible with any offer).
    """
    dicts = parse_qos_profiles(list(profiles))
    all_reliable = bool(dicts) and all(d["reliability"] == "reliable" for d in dicts)
    all_transient = bool(dicts) and all(d["durability"] == "transient_local" for d in dicts)
    return {"reliability": "reliable" if all_reliable or not dicts else "best_effort",
            "durability": "transient_local" if all_transient else "volatile"}


def playback_profile_for_offers(profiles: str | Sequence[Any] | None
                                ) -> dict[str, Any] | None:
    """The recorded offer a player offers again (rosbag2's ``adapt_offer_to_recorded_offers``):
    the recorded profile when all offers agree on reliability, durability, deadline and
    liveliness (``unknown`` policies as ``system_default``), else None (the default
    profile). History and depth are the player's."""
    dicts = parse_qos_profiles(profiles)
    compat = ("reliability", "durability", "deadline", "liveliness", "liveliness_lease_duration")
    if not dicts or not all(all(d[k] == dicts[0][k] for k in compat) for d in dicts):
        return None
    chosen = dict(dicts[0])
    for kind in ("reliability", "durability", "liveliness"):
        if chosen[kind] == "unknown":
            chosen[kind] = "system_default"
    return chosen
