"""Replay regression without ROS: the plan of a replay, and the comparison of outputs.

A replay (:mod:`airbrake_ros.runner.replay`, ``airbrake replay DIR --nodes ...``) feeds the
measured inputs of a recorded experiment into fresh nodes and compares what they publish
with what was recorded. This module holds the parts that need no ROS graph:

* :func:`build_plan` reads the bag into :class:`Step` s. The *trigger* (default
  ``/brake/chamber_pressure``) is the input whose samples the nodes answer.

  ``lockstep`` (bags with ``/clock``, i.e. lockstep bench runs): steps are the trigger's
  distinct stamps ``t``; for each, ``/clock(t)``, every other input sample stamped
  ``<= t`` not sent yet (the reference of the same stamp first, as the controllers wait
  for it), the trigger sample, then the ``late`` inputs stamped ``t`` (those that answer
  the trigger, default ``/brake/valve_command``); the driver then waits for every output
  the recording has with stamp ``t``. The nodes see exactly what they saw when the
  experiment ran, one sample at a time, so a deterministic node reproduces its outputs
  bit for bit.

  ``ordered`` (realtime recordings): the inputs in recorded log-time order, a step per
  trigger sample. Which reference a controller had when a sample arrived is not
  recorded, so differences are expected; they are reported.
* :func:`compare` matches outputs by ``header.stamp`` and compares them field by field
  (:func:`compare_message`: floats and integers by absolute difference, strings and
  array lengths for equality) into a :class:`ReplayReport`; ``compute_time_s`` and
  ``sequence`` are ignored by default (wall-clock time and per-process counters).

Imports the topic names of :mod:`airbrake_ros.interface.topics` only.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from airbrake_ros.interface import topics

MODES = ("lockstep", "ordered")
#: Topics of the graph itself, never inputs or outputs of a replay.
#: (A replay runs in the root namespace: a bag's names are those of its bench's nodes.)
NOT_REPLAYED = tuple(topics.resolve(t) for t in (
    topics.CLOCK, topics.DIAGNOSTICS, topics.ROSOUT, topics.PARAMETER_EVENTS))
DEFAULT_IGNORED_FIELDS = ("compute_time_s", "sequence")
DEFAULT_LATE_INPUTS = (topics.resolve(topics.VALVE_COMMAND),)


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
               trigger: str = topics.resolve(topics.CHAMBER_PRESSURE),
               late_inputs: Iterable[str] = DEFAULT_LATE_INPUTS) -> ReplayPlan:
    """The steps of a replay of ``bag`` (an open :class:`airbrake_ros.bag.reader.Bag`)."""
    inputs, outputs = list(inputs), list(outputs)
    _check_request(bag, inputs, outputs, mode, trigger)
    recording = _read_recording(bag, inputs, outputs, mode, trigger)
    triggers = sorted({s for s, m in recording.stream if m.topic == trigger})
    if not triggers:
        raise ReplayError(f"the bag has no {trigger} samples to replay")
    if mode == "lockstep":
        steps, left_over = _lockstep_steps(recording.stream, trigger, triggers,
                                           set(late_inputs))
    else:
        steps, left_over = _ordered_steps(recording.stream, trigger)
    for step in steps:
        step.expect = tuple(t for t in outputs if step.stamp_ns in recording.recorded[t])
    return ReplayPlan(mode=mode, trigger=trigger,
                      inputs={t: bag.topics[t]["type"] for t in inputs},
                      outputs={t: bag.topics[t]["type"] for t in outputs},
                      steps=steps, recorded=recording.recorded,
                      skipped_inputs=recording.duplicates + left_over,
                      unstamped_outputs=sorted(recording.unstamped))


def _check_request(bag, inputs: list[str], outputs: list[str], mode: str,
                   trigger: str) -> None:
    missing = sorted(t for t in inputs + outputs if t not in bag.topics)
    if missing:
        raise ReplayError(f"the bag has no topic(s) {missing}; it has {sorted(bag.topics)}")
    if trigger not in inputs:
        raise ReplayError(f"the trigger topic {trigger} is not among the inputs {inputs} "
                          "(do the nodes subscribe to it? see --trigger)")
    if mode not in MODES:
        raise ReplayError(f"unknown mode {mode!r}")


@dataclass
class _Recording:
    """A bag read for a replay: the input stream and the recorded outputs."""

    recorded: dict[str, dict[int, Any]]           # output topic -> stamp -> decoded
    stream: list[tuple[int, Any]] = field(default_factory=list)  # (stamp or -1, input)
    unstamped: set[str] = field(default_factory=set)
    duplicates: int = 0                            # re-published input samples


def _read_recording(bag, inputs: list[str], outputs: list[str], mode: str,
                    trigger: str) -> _Recording:
    """Outputs by stamp; inputs in log order, without re-published duplicates (lockstep:
    every input; ordered: the trigger), unstamped inputs at their log time (lockstep) or
    -1 (ordered)."""
    recording = _Recording(recorded={t: {} for t in outputs})
    seen: set[tuple[str, int]] = set()
    for msg in bag.messages(sorted(set(inputs) | set(outputs))):
        decoded = bag.deserialize(msg.data, msg.type)
        stamp = message_stamp_ns(decoded)
        if msg.topic in recording.recorded:
            _record_output(recording, msg.topic, stamp, decoded)
            continue
        if stamp is None:
            stamp = msg.log_time_ns if mode == "lockstep" else -1
        if mode == "lockstep" or msg.topic == trigger:
            key = (msg.topic, stamp)
            if key in seen:  # a re-published sample (lockstep republish after a timeout)
                recording.duplicates += 1
                continue
            seen.add(key)
        recording.stream.append((stamp, msg))
    return recording


def _record_output(recording: _Recording, topic: str, stamp: int | None,
                   decoded: Any) -> None:
    if stamp is None:
        recording.unstamped.add(topic)
    elif stamp not in recording.recorded[topic]:
        recording.recorded[topic][stamp] = decoded


def _lockstep_steps(stream: list[tuple[int, Any]], trigger: str, triggers: list[int],
                    late: set[str]) -> tuple[list[Step], int]:
    """One step per trigger stamp t: every other input stamped <= t not sent yet goes
    before the trigger, except the ``late`` ones stamped t, which go after it. Also the
    number of inputs stamped after the last trigger (not sent)."""
    by_stamp = {s: m for s, m in stream if m.topic == trigger}
    others = sorted(((s, i, m) for i, (s, m) in enumerate(stream) if m.topic != trigger),
                    key=lambda e: (e[0], e[1]))
    steps: list[Step] = []
    k = 0
    for t in triggers:
        step = Step(stamp_ns=t, trigger=by_stamp[t])
        while k < len(others) and others[k][0] <= t:
            s, _i, m = others[k]
            (step.after if m.topic in late and s == t else step.before).append(m)
            k += 1
        steps.append(step)
    return steps, len(others) - k


def _ordered_steps(stream: list[tuple[int, Any]], trigger: str) -> tuple[list[Step], int]:
    """One step per trigger sample with the inputs logged since the previous one; also the
    number of inputs after the last trigger (not sent)."""
    steps: list[Step] = []
    before: list = []
    for stamp, msg in stream:
        if msg.topic == trigger:
            steps.append(Step(stamp_ns=stamp, before=before, trigger=msg))
            before = []
        else:
            before.append(msg)
    return steps, len(before)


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


def write_report(report: ReplayReport, path: str | os.PathLike[str]) -> None:
    Path(path).write_text(json.dumps(report.to_dict(), indent=2) + "\n")
