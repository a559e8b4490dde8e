"""Replay-driven regression: recorded inputs into fresh nodes, outputs against the record.

``airbrake replay DIR --nodes kalman_estimator,gs_mpc`` starts the given executables of
this package as processes (with their parameter files), feeds them the measured inputs of
a recorded experiment and compares what they publish with what was recorded: the check
that a change to an estimator or a controller does not change its behaviour on real data.

Which topics are inputs and outputs comes from the ROS graph once the nodes run: an
*output* is a bag topic that one of the nodes publishes, an *input* a bag topic that one
of them subscribes to and none publishes (``/clock``, ``/diagnostics``, ``/rosout`` and
``/parameter_events`` excepted); ``--inputs``/``--outputs`` override. The *trigger*
(default ``/brake/chamber_pressure``) is the input whose samples the nodes answer.

Modes:

``lockstep`` (the default for bags with ``/clock``, i.e. lockstep bench runs)
    The nodes run with ``use_sim_time``. Steps are the trigger's distinct stamps ``t``;
    for each: ``/clock(t)``, every other input sample stamped ``<= t`` not sent yet (the
    reference of the same stamp first, as the controllers wait for it), the trigger sample,
    then the ``late`` inputs stamped ``t`` (those that answer the trigger, default
    ``/brake/valve_command``); then the driver waits for every output the recording has
    with stamp ``t`` before the next step. The nodes see exactly what they saw when the
    experiment ran, one sample at a time, so a deterministic node reproduces its outputs
    bit for bit (``--tolerance`` 1e-9 by default).
``ordered`` (realtime recordings)
    The nodes run on wall time; the inputs go out in recorded log-time order and after
    each trigger sample the driver waits for the outputs of its stamp. Which reference a
    controller had when a sample arrived is not recorded, so differences are expected;
    they are reported.

Outputs are matched by ``header.stamp`` and compared field by field (floats and integers
by absolute difference, strings and array lengths for equality); ``compute_time_s`` and
``sequence`` are ignored by default (wall-clock time and per-process counters).

The bag reading, planning and comparison here need no ROS; :func:`run_replay` imports
rclpy for the driver node.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

CHAMBER_PRESSURE = "/brake/chamber_pressure"
VALVE_COMMAND = "/brake/valve_command"
CLOCK = "/clock"
NOT_REPLAYED = ("/clock", "/diagnostics", "/rosout", "/parameter_events")
DEFAULT_IGNORED_FIELDS = ("compute_time_s", "sequence")
DEFAULT_LATE_INPUTS = (VALVE_COMMAND,)


class ReplayError(RuntimeError):
    """The replay cannot run (bad bag, unknown node, a node that fails or never answers)."""


# --------------------------------------------------------------------------- stamps
def message_stamp_ns(msg: Any) -> int | None:
    """``header.stamp`` (or a Clock's ``clock``) of a decoded message, in ns; else None."""
    for holder in (getattr(msg, "header", None), msg):
        stamp = getattr(holder, "stamp", None) if holder is not msg else getattr(
            msg, "clock", None)
        if stamp is not None and hasattr(stamp, "sec"):
            return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    return None


# --------------------------------------------------------------------------- plan
@dataclass
class Step:
    """What the driver publishes for one trigger sample and what it then waits for."""

    stamp_ns: int
    before: list = field(default_factory=list)    # BagMessage, in publishing order
    trigger: Any = None
    after: list = field(default_factory=list)
    expect: tuple[str, ...] = ()                  # output topics recorded at this stamp


@dataclass
class ReplayPlan:
    mode: str
    trigger: str
    inputs: dict[str, str]                        # topic -> type
    outputs: dict[str, str]
    steps: list[Step]
    recorded: dict[str, dict[int, Any]]           # topic -> stamp -> decoded message
    skipped_inputs: int = 0                       # duplicates and samples after the end
    unstamped_outputs: list[str] = field(default_factory=list)


def build_plan(bag, inputs: Iterable[str], outputs: Iterable[str], *, mode: str,
               trigger: str = CHAMBER_PRESSURE,
               late_inputs: Iterable[str] = DEFAULT_LATE_INPUTS) -> ReplayPlan:
    """The steps of a replay of ``bag`` (an open :class:`airbrake_ros.bag.reader.Bag`)."""
    inputs = [t for t in inputs]
    outputs = [t for t in outputs]
    missing = sorted(t for t in inputs + outputs if t not in bag.topics)
    if missing:
        raise ReplayError(f"the bag has no topic(s) {missing}; it has {sorted(bag.topics)}")
    if trigger not in inputs:
        raise ReplayError(f"the trigger topic {trigger} is not among the inputs {inputs} "
                          "(do the nodes subscribe to it? see --trigger)")
    if mode not in ("lockstep", "ordered"):
        raise ReplayError(f"unknown mode {mode!r}")
    late = set(late_inputs)
    recorded: dict[str, dict[int, Any]] = {t: {} for t in outputs}
    unstamped: set[str] = set()
    stream: list[tuple[int, Any]] = []          # (stamp or -1, BagMessage) of the inputs
    seen: set[tuple[str, int]] = set()
    skipped = 0
    for msg in bag.messages(sorted(set(inputs) | set(outputs))):
        decoded = bag.deserialize(msg.data, msg.type)
        stamp = message_stamp_ns(decoded)
        if msg.topic in recorded:
            if stamp is None:
                unstamped.add(msg.topic)
            elif stamp not in recorded[msg.topic]:
                recorded[msg.topic][stamp] = decoded
            continue
        if stamp is None:
            stamp = msg.log_time_ns if mode == "lockstep" else -1
        if mode == "lockstep" or msg.topic == trigger:
            key = (msg.topic, stamp)
            if key in seen:  # a re-published sample (lockstep republish after a timeout)
                skipped += 1
                continue
            seen.add(key)
        stream.append((stamp, msg))
    triggers = sorted({s for s, m in stream if m.topic == trigger})
    if not triggers:
        raise ReplayError(f"the bag has no {trigger} samples to replay")
    steps: list[Step] = []
    if mode == "lockstep":
        by_stamp = {s: m for s, m in stream if m.topic == trigger}
        others = sorted(((s, i, m) for i, (s, m) in enumerate(stream) if m.topic != trigger),
                        key=lambda e: (e[0], e[1]))
        k = 0
        for t in triggers:
            step = Step(stamp_ns=t, trigger=by_stamp[t])
            while k < len(others) and others[k][0] <= t:
                s, _i, m = others[k]
                if m.topic in late and s == t:
                    step.after.append(m)
                else:
                    step.before.append(m)
                k += 1
            steps.append(step)
        skipped += len(others) - k
    else:
        before: list = []
        for stamp, msg in stream:
            if msg.topic == trigger:
                steps.append(Step(stamp_ns=stamp, before=before, trigger=msg))
                before = []
            else:
                before.append(msg)
        skipped += len(before)
    for step in steps:
        step.expect = tuple(t for t in outputs if step.stamp_ns in recorded[t])
    return ReplayPlan(mode=mode, trigger=trigger,
                      inputs={t: bag.topics[t]["type"] for t in inputs},
                      outputs={t: bag.topics[t]["type"] for t in outputs},
                      steps=steps, recorded=recorded, skipped_inputs=skipped,
                      unstamped_outputs=sorted(unstamped))


# --------------------------------------------------------------------------- comparing
@dataclass
class FieldStats:
    topic: str
    field: str
    compared: int = 0
    max_abs_diff: float = 0.0
    at_stamp_ns: int | None = None
    recorded: Any = None
    replayed: Any = None

    def add(self, diff: float, stamp: int, a: Any, b: Any) -> None:
        self.compared += 1
        if diff > self.max_abs_diff or (math.isinf(diff) and self.at_stamp_ns is None):
            self.max_abs_diff = diff
            self.at_stamp_ns = stamp
            self.recorded, self.replayed = a, b


def _is_constant(name: str) -> bool:
    """A ``.msg`` constant (``STATUS_OK``): rosbags lists them among the fields."""
    return name.upper() == name and any(c.isalpha() for c in name)


def _is_array(value: Any) -> bool:
    return isinstance(value, (list, tuple)) or type(value).__name__ == "ndarray"


def _scalar_diff(a: Any, b: Any) -> float:
    if isinstance(a, str) or isinstance(b, str) or isinstance(a, bytes):
        return 0.0 if a == b else math.inf
    try:
        fa, fb = float(a), float(b)
    except (TypeError, ValueError):
        return 0.0 if a == b else math.inf
    if math.isnan(fa) or math.isnan(fb):
        return 0.0 if math.isnan(fa) and math.isnan(fb) else math.inf
    if fa == fb:  # also equal infinities
        return 0.0
    return abs(fa - fb)


def compare_message(recorded: Any, replayed: Any, ignore: Iterable[str] = (),
                    prefix: str = "") -> dict[str, tuple[float, Any, Any]]:
    """Field path -> (absolute difference, recorded value, replayed value), recursively.

    Strings, bools, integers and floats compare by value (a string or array-length
    mismatch, or NaN against a number, is an infinite difference); ``header.stamp`` is
    the matching key and is skipped; names in ``ignore`` are skipped at any depth.
    """
    ignore = set(ignore)
    out: dict[str, tuple[float, Any, Any]] = {}

    def walk(a: Any, b: Any, path: str) -> None:
        if dataclasses.is_dataclass(a) and not isinstance(a, type):
            for f in dataclasses.fields(a):
                if f.name in ignore or (path.endswith("header") and f.name == "stamp") \
                        or f.name.startswith("__") or _is_constant(f.name):
                    continue
                walk(getattr(a, f.name), getattr(b, f.name, None),
                     f"{path}.{f.name}" if path else f.name)
        elif _is_array(a) or _is_array(b):
            la, lb = list(a) if _is_array(a) else [a], list(b) if _is_array(b) else [b]
            if len(la) != len(lb):
                out[path + "[len]"] = (math.inf, len(la), len(lb))
                return
            worst = (0.0, None, None)
            for x, y in zip(la, lb):
                if dataclasses.is_dataclass(x):
                    walk(x, y, path + "[]")
                    continue
                d = _scalar_diff(x, y)
                if d > worst[0] or worst[1] is None:
                    worst = (d, x, y)
            if worst[1] is not None or not la:
                out[path] = worst
        else:
            out[path] = (_scalar_diff(a, b), a, b)

    walk(recorded, replayed, prefix)
    return out


@dataclass
class ReplayReport:
    bag: str
    nodes: list[str]
    mode: str
    tolerance: float
    steps: int
    inputs: dict[str, str]
    outputs: dict[str, str]
    fields: list[FieldStats]
    missing: dict[str, int]        # recorded outputs the nodes did not publish
    extra: dict[str, int]          # outputs published for stamps the recording lacks
    unanswered_steps: int          # steps without any recorded output, unanswered
    wall_s: float = 0.0
    ignored_fields: tuple[str, ...] = DEFAULT_IGNORED_FIELDS
    notes: list[str] = field(default_factory=list)

    @property
    def max_abs_diff(self) -> float:
        return max((f.max_abs_diff for f in self.fields), default=0.0)

    @property
    def worst(self) -> FieldStats | None:
        return max(self.fields, key=lambda f: f.max_abs_diff, default=None)

    @property
    def passed(self) -> bool:
        compared = sum(f.compared for f in self.fields)
        return compared > 0 and self.max_abs_diff <= self.tolerance and \
            not any(self.missing.values())

    def to_dict(self) -> dict[str, Any]:
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return str(v)
            if isinstance(v, (int, float, str, bool)) or v is None:
                return v
            return repr(v)
        return {
            "bag": self.bag, "nodes": self.nodes, "mode": self.mode,
            "tolerance": self.tolerance, "steps": self.steps, "inputs": self.inputs,
            "outputs": self.outputs, "passed": self.passed,
            "max_abs_diff": clean(self.max_abs_diff), "wall_s": self.wall_s,
            "ignored_fields": list(self.ignored_fields),
            "missing": self.missing, "extra": self.extra,
            "unanswered_steps": self.unanswered_steps, "notes": self.notes,
            "fields": [{"topic": f.topic, "field": f.field, "compared": f.compared,
                        "max_abs_diff": clean(f.max_abs_diff),
                        "at_stamp_s": None if f.at_stamp_ns is None else f.at_stamp_ns / 1e9,
                        "recorded": clean(f.recorded), "replayed": clean(f.replayed)}
                       for f in self.fields],
        }

    def format(self) -> str:
        lines = [f"replay of {self.bag} into {', '.join(self.nodes)} ({self.mode}, "
                 f"{self.steps} steps, {self.wall_s:.1f} s)",
                 f"  inputs:  {', '.join(self.inputs)}",
                 f"  outputs: {', '.join(self.outputs)}"
                 + (f"  (ignored fields: {', '.join(self.ignored_fields)})"
                    if self.ignored_fields else "")]
        width = max((len(f"{f.topic} {f.field}") for f in self.fields), default=20)
        lines.append(f"  {'output field'.ljust(width)}  compared  max |diff|   at t [s]")
        for f in self.fields:
            at = "" if f.at_stamp_ns is None or f.max_abs_diff == 0 else \
                f"{f.at_stamp_ns / 1e9:.3f}"
            lines.append(f"  {(f.topic + ' ' + f.field).ljust(width)}  {f.compared:8d}  "
                         f"{f.max_abs_diff:<11.3g} {at}")
        for topic, n in self.missing.items():
            if n:
                lines.append(f"  {topic}: {n} recorded messages were not published again")
        for topic, n in self.extra.items():
            if n:
                lines.append(f"  {topic}: {n} messages for stamps the recording lacks "
                             "(not compared)")
        if self.unanswered_steps:
            lines.append(f"  {self.unanswered_steps} step(s) without recorded output were "
                         "not answered (e.g. the last sample of the experiment)")
        lines.extend(f"  note: {n}" for n in self.notes)
        worst = self.worst
        where = f" ({worst.topic} {worst.field} at t = {worst.at_stamp_ns / 1e9:.3f} s: "\
            f"recorded {worst.recorded!r}, replayed {worst.replayed!r})" \
            if worst is not None and worst.max_abs_diff > 0 and worst.at_stamp_ns else ""
        lines.append(f"largest difference: {self.max_abs_diff:.3g}{where}; tolerance "
                     f"{self.tolerance:g}: {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(lines)


def compare(plan: ReplayPlan, replayed: dict[str, dict[int, Any]], *, tolerance: float,
            ignore: Iterable[str] = DEFAULT_IGNORED_FIELDS, bag: str = "",
            nodes: list[str] | None = None, unanswered: int = 0) -> ReplayReport:
    """Compare replayed outputs (topic -> stamp -> decoded message) with the recorded."""
    ignore = tuple(ignore)
    stats: dict[tuple[str, str], FieldStats] = {}
    missing, extra = {}, {}
    last_stamp = plan.steps[-1].stamp_ns if plan.steps else None
    first_stamp = plan.steps[0].stamp_ns if plan.steps else None
    for topic in plan.outputs:
        rec = plan.recorded.get(topic, {})
        got = replayed.get(topic, {})
        in_range = {s for s in rec if first_stamp is not None and first_stamp <= s <= last_stamp}
        missing[topic] = len([s for s in in_range if s not in got])
        extra[topic] = len([s for s in got if s not in rec])
        for stamp in sorted(in_range & set(got)):
            for path, (diff, a, b) in compare_message(rec[stamp], got[stamp], ignore).items():
                key = (topic, path)
                if key not in stats:
                    stats[key] = FieldStats(topic, path)
                stats[key].add(diff, stamp, a, b)
    notes = []
    if plan.skipped_inputs:
        notes.append(f"{plan.skipped_inputs} recorded input messages not sent (re-published"
                     " duplicates, or after the last trigger sample)")
    if plan.unstamped_outputs:
        notes.append(f"outputs without header.stamp are not compared: "
                     f"{plan.unstamped_outputs}")
    return ReplayReport(bag=bag, nodes=list(nodes or []), mode=plan.mode,
                        tolerance=tolerance, steps=len(plan.steps), inputs=plan.inputs,
                        outputs=plan.outputs, fields=list(stats.values()), missing=missing,
                        extra=extra, unanswered_steps=unanswered, ignored_fields=ignore,
                        notes=notes)


# --------------------------------------------------------------------------- nodes
def package_executables() -> list[str]:
    """Console scripts of the airbrake_ros distribution (the nodes one may replay into)."""
    import importlib.metadata as md

    try:
        dist = md.distribution("airbrake_ros")
    except md.PackageNotFoundError:
        return []
    return sorted(e.name for e in dist.entry_points if e.group == "console_scripts"
                  and e.name != "airbrake")


def default_params_files(executable: str) -> list[str]:
    """The package's ``config/*.yaml`` files with a section for node ``executable``."""
    from airbrake_ros.system.config import config_dir
    from airbrake_ros.core.parameters import _yaml_load

    out = []
    for path in sorted(config_dir().glob("*.yaml")):
        try:
            with open(path, encoding="utf-8") as stream:
                doc = _yaml_load(stream)
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and (executable in doc or "/" + executable in doc):
            out.append(str(path))
    return out


# --------------------------------------------------------------------------- driver
def _stable_graph(node, own: str, topics: Iterable[str]) -> dict[str, dict[str, set]]:
    """Per bag topic, the other nodes publishing / subscribing to it."""
    out = {}
    for topic in topics:
        pubs = {i.node_name for i in node.get_publishers_info_by_topic(topic)
                if i.node_name != own}
        subs = {i.node_name for i in node.get_subscriptions_info_by_topic(topic)
                if i.node_name != own}
        if pubs or subs:
            out[topic] = {"pub": pubs, "sub": subs}
    return out


def run_replay(bag_dir: str | os.PathLike[str], nodes: list[str], *,  # noqa: C901
               params_files: list[str] | None = None, mode: str = "auto",
               tolerance: float = 1e-9, trigger: str = CHAMBER_PRESSURE,
               inputs: list[str] | None = None, outputs: list[str] | None = None,
               late_inputs: Iterable[str] = DEFAULT_LATE_INPUTS,
               ignore_fields: Iterable[str] = DEFAULT_IGNORED_FIELDS,
               domain_id: int | None = None, log_dir: str | os.PathLike[str] | None = None,
               step_timeout_s: float = 10.0, republish_s: float = 0.5,
               unanswered_wait_s: float = 0.3, startup_timeout_s: float = 60.0,
               node_args: list[str] | None = None,
               log: Callable[[str], None] = print) -> ReplayReport:
    """Start ``nodes``, replay ``bag_dir`` into them, compare; see the module docstring.

    Raises:
        ReplayError: with a one-line reason (bag, nodes, graph, timeouts).
    """
    import tempfile

    from airbrake_ros.bag.reader import BagReadError, open_bag
    from airbrake_ros.runner.session import choose_domain_id
    from airbrake_ros.runner.processes import ProcessGroup

    if not nodes:
        raise ReplayError("no node to replay into (--nodes)")
    known = package_executables()
    unknown = [n for n in nodes if known and n not in known]
    if unknown:
        raise ReplayError(f"unknown node executable(s) {unknown}; this package has: "
                          + ", ".join(known))
    for f in params_files or []:
        if not Path(f).is_file():
            raise ReplayError(f"--params-file {f}: no such file")
    try:
        bag = open_bag(bag_dir)
    except BagReadError as exc:
        raise ReplayError(str(exc)) from None
    own = "airbrake_replay"
    group = None
    started = False
    remove_logs = None
    try:
        if mode == "auto":
            mode = "lockstep" if CLOCK in bag.topics else "ordered"
        if mode not in ("lockstep", "ordered"):
            raise ReplayError(f"unknown mode {mode!r}: use lockstep, ordered or auto")
        domain = choose_domain_id(domain_id)
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION",
                                                     "rmw_fastrtps_cpp"),
                   PYTHONUNBUFFERED="1")
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID",
                                               "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                               "RMW_IMPLEMENTATION")})
        logs = Path(log_dir) if log_dir else Path(tempfile.mkdtemp(prefix="airbrake_replay_"))
        group = ProcessGroup(logs, env)
        sim_time = "true" if mode == "lockstep" else "false"
        for exe in nodes:
            files = params_files if params_files else default_params_files(exe)
            args = [a for f in files for a in ("--params-file", str(f))]
            args += ["-p", f"use_sim_time:={sim_time}"] + list(node_args or [])
            group.start(exe, exe, args)
        log(f"replay: domain {domain}, {mode}, nodes {', '.join(nodes)} (logs in {logs})")

        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from airbrake_ros.bag.msgdef import import_message_type
        from airbrake_ros.ros import stamps
        from airbrake_ros.ros.bag_qos import playback_qos_for_offers
        from airbrake_ros.ros.qos import CLOCK_QOS

        rclpy.init(args=[])
        started = True
        node = rclpy.create_node(own)
        executor = SingleThreadedExecutor()
        executor.add_node(node)

        def check_nodes(what: str) -> None:
            failed = group.failed()
            if failed:
                n = failed[0]
                raise ReplayError(f"{n.name} exited with code {n.process.returncode} while "
                                  f"{what}:\n{group.tail(n)}")

        def spin_until(predicate, timeout_s: float, what: str) -> bool:
            deadline = time.monotonic() + timeout_s
            while not predicate():
                check_nodes(what)
                if time.monotonic() > deadline:
                    return False
                executor.spin_once(timeout_sec=0.005)
            return True

        # --- who subscribes and publishes what ------------------------------------
        candidates = [t for t in bag.topics if t not in NOT_REPLAYED]
        state = {"graph": {}, "since": time.monotonic()}

        def graph_settled() -> bool:
            names = {n for n, _ns in node.get_node_names_and_namespaces()} - {own}
            graph = _stable_graph(node, own, candidates)
            if graph != state["graph"]:
                state["graph"], state["since"] = graph, time.monotonic()
                return False
            return len(names) >= len(nodes) and bool(graph) and \
                time.monotonic() - state["since"] > 1.0
        if not spin_until(graph_settled, startup_timeout_s,
                          "waiting for the nodes to appear"):
            raise ReplayError(f"the nodes did not appear, or use none of the bag's topics, "
                              f"within {startup_timeout_s:.0f} s (logs in {logs})")
        graph = state["graph"]
        found_out = [t for t in candidates if graph.get(t, {}).get("pub")]
        found_in = [t for t in candidates if graph.get(t, {}).get("sub") and t not in found_out]
        outputs = list(outputs) if outputs else found_out
        inputs = list(inputs) if inputs else found_in
        if not outputs:
            raise ReplayError(f"the nodes publish none of the bag's topics "
                              f"({sorted(candidates)}): nothing to compare")
        log(f"replay: inputs {', '.join(inputs)}; outputs {', '.join(outputs)}")
        plan = build_plan(bag, inputs, outputs, mode=mode, trigger=trigger,
                          late_inputs=late_inputs)

        # --- publishers and subscriptions -------------------------------------------
        pubs = {}
        for topic in inputs:
            try:
                msg_type = import_message_type(plan.inputs[topic])
            except (LookupError, ValueError) as exc:
                raise ReplayError(f"cannot publish {topic}: {exc}") from None
            pubs[topic] = node.create_publisher(
                msg_type, topic, playback_qos_for_offers(bag.topics[topic]["qos"], depth=1000))
        clock_pub = None
        if mode == "lockstep":
            from rosgraph_msgs.msg import Clock
            clock_pub = node.create_publisher(Clock, CLOCK, CLOCK_QOS)
        replayed: dict[str, dict[int, Any]] = {t: {} for t in outputs}

        def make_callback(topic: str, type_name: str):
            store = replayed[topic]

            def on_output(data: bytes) -> None:
                decoded = bag.deserialize(data, type_name)
                stamp = message_stamp_ns(decoded)
                if stamp is not None and stamp not in store:
                    store[stamp] = decoded
            return on_output
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        out_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
        subs = []
        for topic in outputs:
            try:
                msg_type = import_message_type(plan.outputs[topic])
            except (LookupError, ValueError) as exc:
                raise ReplayError(f"cannot subscribe to {topic}: {exc}") from None
            subs.append(node.create_subscription(
                msg_type, topic, make_callback(topic, plan.outputs[topic]), out_qos,
                raw=True))

        def matched() -> bool:
            ok_in = all(p.get_subscription_count() >= len(graph.get(t, {}).get("sub", ()))
                        for t, p in pubs.items())
            ok_out = all(s.get_publisher_count() >= 1 for s in subs)
            ok_clock = clock_pub is None or clock_pub.get_subscription_count() >= 1
            return ok_in and ok_out and ok_clock
        if not spin_until(matched, startup_timeout_s, "matching the replay's topics"):
            raise ReplayError("the replay's publishers and subscriptions did not match the "
                              f"nodes within {startup_timeout_s:.0f} s")
        spin_until(lambda: False, 0.2, "letting discovery settle")

        # --- the steps --------------------------------------------------------------
        def publish_step(step: Step) -> None:
            if clock_pub is not None:
                clock_pub.publish(Clock(clock=stamps.to_time_msg(step.stamp_ns)))
            for m in step.before:
                pubs[m.topic].publish(m.data)
            pubs[step.trigger.topic].publish(step.trigger.data)
            for m in step.after:
                pubs[m.topic].publish(m.data)

        unanswered = 0
        t0 = time.monotonic()
        for index, step in enumerate(plan.steps):
            publish_step(step)
            if step.expect:
                def done(step=step):
                    return all(step.stamp_ns in replayed[t] for t in step.expect)
                deadline = time.monotonic() + step_timeout_s
                while not spin_until(done, republish_s, "replaying"):
                    if time.monotonic() > deadline:
                        lacking = [t for t in step.expect if step.stamp_ns not in replayed[t]]
                        raise ReplayError(
                            f"step {index + 1}/{len(plan.steps)} (t = "
                            f"{step.stamp_ns / 1e9:.3f} s): no {', '.join(lacking)} from the "
                            f"nodes within {step_timeout_s:.0f} s (logs in {logs})")
                    publish_step(step)  # a sample lost to a late match: send it again
            else:
                if not spin_until(lambda step=step: any(
                        step.stamp_ns in replayed[t] for t in outputs),
                        unanswered_wait_s, "replaying"):
                    unanswered += 1
        spin_until(lambda: False, 0.1, "collecting the last outputs")
        wall = time.monotonic() - t0
        report = compare(plan, replayed, tolerance=tolerance, ignore=ignore_fields,
                         bag=str(bag.path), nodes=nodes, unanswered=unanswered)
        report.wall_s = wall
        if not log_dir and report.passed:
            remove_logs = logs  # a temporary directory nobody needs after a pass
        return report
    except BagReadError as exc:  # e.g. a payload that the bag's definitions cannot decode
        raise ReplayError(str(exc)) from None
    finally:
        if started:
            import rclpy
            rclpy.try_shutdown()
        if group is not None:
            codes = group.stop()
            bad = {k: v for k, v in codes.items() if v not in (0, -2, 130)}
            if bad:
                print(f"replay: node exit codes {bad}", file=sys.stderr)
        bag.close()
        if remove_logs is not None:
            import shutil
            shutil.rmtree(remove_logs, ignore_errors=True)


def write_report(report: ReplayReport, path: str | os.PathLike[str]) -> None:
    Path(path).write_text(json.dumps(report.to_dict(), indent=2) + "\n")
