"""``airbrake status``: the whole running bench at a glance, as a diagnostic aggregator.

Joins the domain (``--domain-id`` or ``ROS_DOMAIN_ID``) for ``--wait-s`` seconds and
prints, per role (valve side, controllers, estimator, reference, recorder), every node's
level and message with its key counts; the valve side's command owner, arming and
emergency stop; the recorder's health (messages, lost, dropped). Nodes that sent no
diagnostics are STALE. Exit code 0 when nothing is in ERROR or STALE, else 1.
"""

from __future__ import annotations

import argparse
import json
import os

#: Key-values worth a line: the valve side's protection, the counts of rejections and of
#: lost messages, the liveness watches, the recorder's totals.
HIGHLIGHTS = ("mode", "armed", "owner", "emergency_stop", "envelope", "state",
              "rejected_commands", "accepted_commands", "steps", "messages_total",
              "lost_messages", "dropped_messages", "references_refused_above_envelope")
COUNTED = ("rejected_", "lost:", "_publishers_lost", "_deadlines_missed")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--domain-id", type=int, default=None,
                        help="ROS domain of the bench (default: ROS_DOMAIN_ID)")
    parser.add_argument("--wait-s", type=float, default=2.0,
                        help="how long to listen (diagnostics come every 0.5-1 s)")
    parser.add_argument("--json", action="store_true", help="print JSON instead")


def _highlights(values: dict) -> str:
    parts = [f"{k}={values[k]}" for k in HIGHLIGHTS if values.get(k) not in (None, "")]
    parts += [f"{k}={v}" for k, v in values.items()
              if any(c in k for c in COUNTED) and v not in ("0", "")
              and k not in HIGHLIGHTS]
    return ", ".join(parts)


def format_status(status: dict) -> str:
    """The text of ``airbrake status`` from :meth:`BenchStatus.as_dict`."""
    lines = [f"bench: {status['level']} ({len(status['nodes'])} nodes: "
             f"{', '.join(status['nodes']) or 'none'})"]
    for group, components in status["groups"].items():
        lines.append(f"{group}:")
        for c in components:
            name = c["node"] + (f": {c['component']}" if c["component"] else "")
            lines.append(f"  {c['level']:<5} {name}: {c['message']}")
            extra = _highlights(c["values"])
            if extra:
                lines.append(f"        {extra}")
    owner = status["owner"]
    if owner is None:
        lines.append("valve owner: no valve side answered")
    else:
        last = (f"; last applied u={owner['last_applied_u']:.3f} "
                f"#{owner['last_applied_sequence']} of {owner['last_applied_controller']}"
                if owner["has_applied_command"] else "")
        lines.append(f"valve owner: {owner['owner'] or 'none'} "
                     f"({'armed' if owner['armed'] else 'disarmed'}; previous "
                     f"{owner['previous_owner'] or 'none'}{last})")
    pressed = [s for s, i in status["emergency_inputs"].items() if i["pressed"]]
    lines.append("emergency stop inputs: " + (", ".join(f"{s} PRESSED" for s in pressed)
                                              if pressed else "none pressed"))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from airbrake_ros.ros.status_probe import probe  # rclpy only for this command
    status = probe(args.wait_s).as_dict()
    print(json.dumps(status, indent=2) if args.json else format_status(status))
    return 0 if status["level"] in ("OK", "WARN") else 1
