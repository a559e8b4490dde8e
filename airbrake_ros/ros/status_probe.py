"""``airbrake status``'s look at a running bench, as a diagnostic aggregator would.

:func:`probe` joins the domain for a moment with a node of its own context and collects
the graph's nodes, every ``/diagnostics`` status (the latest of each), the valve side's
latched ``/brake/valve_owner`` and the latched emergency stop inputs. It returns plain
data (:class:`BenchStatus`): the components grouped by role (valve side, controllers,
estimator, reference, recorder, other), each with its level, message and key-values, and
every node that sent no diagnostics in the window as STALE, so that the command line only
prints.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import rclpy
from airbrake_msgs.msg import EmergencyStop, ValveOwner
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from airbrake_ros.interface import topics
from airbrake_ros.ros.diagnostics import level_value
from airbrake_ros.ros.qos import DIAGNOSTICS_QOS, LATCHED_QOS

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}

#: Roles of the bench's nodes, in the order they are shown.
GROUPS = (("valve side", ("plant_sim", "can_bridge")),
          ("controllers", ("pid_controller", "gs_mpc", "prbs_exciter")),
          ("estimator", ("kalman_estimator",)),
          ("reference", ("reference_generator",)),
          ("recorder", ("mcap_recorder",)))
#: Nodes that are no part of the bench (the probe itself, the bench session's node).
IGNORED = ("airbrake_status", "airbrake_bench", "airbrake_bench_progress")


@dataclass
class ComponentStatus:
    node: str
    component: str
    level: int
    message: str
    values: dict[str, str] = field(default_factory=dict)
    age_s: float = 0.0      # since the status was received


@dataclass
class BenchStatus:
    nodes: list[str]
    groups: dict[str, list[ComponentStatus]]
    owner: dict | None                   # the latest /brake/valve_owner, or None
    emergency_inputs: dict[str, dict]    # source -> {pressed, reason}

    @property
    def level(self) -> int:
        levels = [c.level for cs in self.groups.values() for c in cs]
        return max(levels) if levels else STALE

    def as_dict(self) -> dict:
        return {"level": LEVEL_NAMES[self.level], "nodes": self.nodes,
                "groups": {g: [dict(c.__dict__, level=LEVEL_NAMES[c.level]) for c in cs]
                           for g, cs in self.groups.items()},
                "owner": self.owner, "emergency_inputs": self.emergency_inputs}


def _group_of(node: str) -> str:
    for group, members in GROUPS:
        if node in members:
            return group
    return "other"


class _Probe:
    def __init__(self):
        self._context = Context()
        rclpy.init(args=[], context=self._context)
        self.node = rclpy.create_node("airbrake_status", context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self.statuses: dict[tuple[str, str], tuple[float, object]] = {}
        self.owner: ValveOwner | None = None
        self.inputs: dict[str, EmergencyStop] = {}
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag,
                                      DIAGNOSTICS_QOS)
        self.node.create_subscription(ValveOwner, topics.VALVE_OWNER, self._on_owner,
                                      LATCHED_QOS)
        self.node.create_subscription(EmergencyStop, topics.EMERGENCY_STOP,
                                      lambda m: self.inputs.__setitem__(m.source, m),
                                      LATCHED_QOS)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.monotonic()
        for status in msg.status:
            node, _sep, component = status.name.partition(": ")
            self.statuses[(node, component)] = (now, status)

    def _on_owner(self, msg: ValveOwner) -> None:
        self.owner = msg

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._executor.spin_once(timeout_sec=0.05)

    def graph_nodes(self) -> list[str]:
        return sorted(name for name, _ns in self.node.get_node_names_and_namespaces()
                      if name not in IGNORED)

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self._context)


def probe(wait_s: float = 2.0) -> BenchStatus:
    """Watch the domain (``ROS_DOMAIN_ID``) for ``wait_s`` seconds; what the bench says."""
    p = _Probe()
    try:
        p.spin(wait_s)
        nodes = p.graph_nodes()
        now = time.monotonic()
        groups: dict[str, list[ComponentStatus]] = {g: [] for g, _m in GROUPS}
        groups["other"] = []
        reported = set()
        for (node, component), (t, status) in sorted(p.statuses.items()):
            if node in IGNORED:
                continue
            reported.add(node)
            groups[_group_of(node)].append(ComponentStatus(
                node, component, level_value(status.level), status.message,
                {kv.key: kv.value for kv in status.values}, round(now - t, 3)))
        for node in nodes:
            if node not in reported:
                groups[_group_of(node)].append(ComponentStatus(
                    node, "", STALE, f"no diagnostics within {wait_s:g} s"))
        owner = None
        if p.owner is not None:
            o = p.owner
            owner = {"owner": o.owner, "previous_owner": o.previous_owner, "armed": o.armed,
                     "measured_pressure_pa": o.measured_pressure_pa,
                     "has_applied_command": o.has_applied_command,
                     "last_applied_u": o.last_applied_u,
                     "last_applied_sequence": o.last_applied_sequence,
                     "last_applied_controller": o.last_applied_controller}
        inputs = {s: {"pressed": m.pressed, "reason": m.reason} for s, m in p.inputs.items()}
        return BenchStatus(nodes, {g: cs for g, cs in groups.items() if cs}, owner, inputs)
    finally:
        p.close()
