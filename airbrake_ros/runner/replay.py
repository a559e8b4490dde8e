"""Replay-driven regression: recorded inputs into fresh nodes, outputs against the record.

``airbrake replay DIR --nodes kalman_estimator,gs_mpc`` starts the given executables of
this package as processes (with their parameter files), feeds them the measured inputs of
a recorded experiment and compares what they publish with what was recorded: the check
that a change to an estimator or a controller does not change its behaviour on real data.

Which topics are inputs and outputs comes from the ROS graph once the nodes run: an
*output* is a bag topic that one of the nodes publishes, an *input* a bag topic that one
of them subscribes to and none publishes (``/clock``, ``/diagnostics``, ``/rosout`` and
``/parameter_events`` excepted); ``--inputs``/``--outputs`` override. The plan (what is
sent in which step, lockstep or ordered) and the comparison are
:mod:`airbrake_ros.analysis.replay`; the node that publishes and collects is
:mod:`airbrake_ros.ros.replay_driver`. This module starts the processes and runs the steps:
after each step it waits for the outputs the recording has for its stamp, sending the step
again every ``republish_s`` (a sample lost to a late match), and gives up after
``step_timeout_s``.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable

from airbrake_ros.analysis.replay import (
    DEFAULT_IGNORED_FIELDS,
    DEFAULT_LATE_INPUTS,
    MODES,
    NOT_REPLAYED,
    ReplayError,
    ReplayPlan,
    ReplayReport,
    Step,
    build_plan,
    compare,
    message_stamp_ns,
)
from airbrake_ros.bag.reader import BagReadError, open_bag
from airbrake_ros.interface import topics
from airbrake_ros.runner.processes import ProcessGroup
from airbrake_ros.runner.session import STOPPED_CLEANLY, choose_domain_id, join_domain

if TYPE_CHECKING:
    from airbrake_ros.ros.replay_driver import Graph, ReplayDriver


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
    """The files ``airbrake bench`` starts node ``executable`` with (its base parameter
    files) that have a section for it; the shipped alternatives (``pid_paper.yaml``,
    ``gs_mpc_paper.yaml``, ...) are given with ``--params-file``."""
    from airbrake_ros.core.parameters import yaml_load_ros
    from airbrake_ros.runner.experiment import BASE_FILES
    from airbrake_ros.system.config import config_dir

    out = []
    for path in (config_dir() / name for name in BASE_FILES):
        try:
            with open(path, encoding="utf-8") as stream:
                doc = yaml_load_ros(stream)
        except (OSError, ValueError):
            continue
        if isinstance(doc, dict) and (executable in doc or "/" + executable in doc):
            out.append(str(path))
    return out


def _check_request(nodes: list[str], params_files: list[str] | None) -> None:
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


def _replay_mode(mode: str, bag) -> str:
    if mode == "auto":
        mode = "lockstep" if topics.CLOCK in bag.topics else "ordered"
    if mode not in MODES:
        raise ReplayError(f"unknown mode {mode!r}: use lockstep, ordered or auto")
    return mode


# --------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class Timing:
    """How long a replay waits (wall seconds)."""

    step_timeout_s: float = 10.0      # for the outputs of one step
    republish_s: float = 0.5          # before sending a step again
    unanswered_wait_s: float = 0.3    # for an output of a step the recording has none of
    startup_timeout_s: float = 60.0   # for the nodes to appear and match


class _Replay:
    """The node processes, the driver node and what they replayed, for one bag."""

    def __init__(self, bag, nodes: list[str], timing: Timing, log: Callable[[str], None]):
        self.bag, self.nodes, self.timing, self.log = bag, nodes, timing, log
        self.group: ProcessGroup | None = None
        self.driver: ReplayDriver | None = None
        self.logs: Path | None = None
        self.keep_logs = True
        self.graph: Graph = {}
        self.replayed: dict[str, dict[int, Any]] = {}

    # --- processes
    def start_nodes(self, mode: str, params_files: list[str] | None, domain_id: int | None,
                    log_dir: str | os.PathLike[str] | None,
                    node_args: list[str] | None) -> None:
        domain = choose_domain_id(domain_id)
        env = join_domain(domain)
        self.logs = Path(log_dir) if log_dir else Path(
            tempfile.mkdtemp(prefix="airbrake_replay_"))
        self.group = ProcessGroup(self.logs, env)
        sim_time = "true" if mode == "lockstep" else "false"
        for exe in self.nodes:
            files = params_files if params_files else default_params_files(exe)
            args = [a for f in files for a in ("--params-file", str(f))]
            args += ["-p", f"use_sim_time:={sim_time}"] + list(node_args or [])
            self.group.start(exe, exe, args)
        self.log(f"replay: domain {domain}, {mode}, nodes {', '.join(self.nodes)} "
                 f"(logs in {self.logs})")

    def _checker(self, what: str) -> Callable[[], None]:
        def check() -> None:
            failed = self.group.failed()
            if failed:
                n = failed[0]
                raise ReplayError(f"{n.name} exited with code {n.process.returncode} while "
                                  f"{what}:\n{self.group.tail(n)}")
        return check

    def _spin_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> bool:
        return self.driver.spin_until(predicate, timeout_s, self._checker(what))

    # --- the graph
    def connect(self) -> None:
        # rclpy only now: the replay's planning and comparison need no ROS
        from airbrake_ros.ros.replay_driver import ReplayDriver
        self.driver = ReplayDriver()

    def discover(self, inputs: list[str] | None,
                 outputs: list[str] | None) -> tuple[list[str], list[str]]:
        """Inputs and outputs from the graph once it has been stable for a second (or as
        given)."""
        candidates = [t for t in self.bag.topics if t not in NOT_REPLAYED]
        since = [time.monotonic()]

        def settled() -> bool:
            graph = self.driver.graph(candidates)
            if graph != self.graph:
                self.graph, since[0] = graph, time.monotonic()
                return False
            return len(self.driver.other_nodes()) >= len(self.nodes) and bool(graph) and \
                time.monotonic() - since[0] > 1.0
        timeout = self.timing.startup_timeout_s
        if not self._spin_until(settled, timeout, "waiting for the nodes to appear"):
            raise ReplayError(f"the nodes did not appear, or use none of the bag's topics, "
                              f"within {timeout:.0f} s (logs in {self.logs})")
        found_out = [t for t in candidates if self.graph.get(t, {}).get("pub")]
        found_in = [t for t in candidates
                    if self.graph.get(t, {}).get("sub") and t not in found_out]
        outputs = list(outputs) if outputs else found_out
        inputs = list(inputs) if inputs else found_in
        if not outputs:
            raise ReplayError(f"the nodes publish none of the bag's topics "
                              f"({sorted(candidates)}): nothing to compare")
        self.log(f"replay: inputs {', '.join(inputs)}; outputs {', '.join(outputs)}")
        return inputs, outputs

    def open_topics(self, plan: ReplayPlan) -> None:
        """Publishers of the inputs, subscriptions of the outputs, matched to the nodes."""
        for topic, type_name in plan.inputs.items():
            try:
                self.driver.add_input(topic, type_name, self.bag.topics[topic]["qos"])
            except (LookupError, ValueError) as exc:
                raise ReplayError(f"cannot publish {topic}: {exc}") from None
        if plan.mode == "lockstep":
            self.driver.add_clock()
        self.replayed = {t: {} for t in plan.outputs}
        for topic, type_name in plan.outputs.items():
            try:
                self.driver.add_output(topic, type_name, self._collector(topic, type_name))
            except (LookupError, ValueError) as exc:
                raise ReplayError(f"cannot subscribe to {topic}: {exc}") from None
        subscribers = {t: len(self.graph.get(t, {}).get("sub", ())) for t in plan.inputs}
        timeout = self.timing.startup_timeout_s
        if not self._spin_until(lambda: self.driver.matched(subscribers), timeout,
                                "matching the replay's topics"):
            raise ReplayError("the replay's publishers and subscriptions did not match the "
                              f"nodes within {timeout:.0f} s")
        self._spin_until(lambda: False, 0.2, "letting discovery settle")

    def _collector(self, topic: str, type_name: str) -> Callable[[bytes], None]:
        store = self.replayed[topic]

        def on_output(data: bytes) -> None:
            decoded = self.bag.deserialize(data, type_name)
            stamp = message_stamp_ns(decoded)
            if stamp is not None and stamp not in store:
                store[stamp] = decoded
        return on_output

    # --- the steps
    def run(self, plan: ReplayPlan) -> tuple[int, float]:
        """Every step of ``plan``; the number of unanswered steps and the wall time."""
        unanswered = 0
        t0 = time.monotonic()
        for index, step in enumerate(plan.steps):
            self._publish(step)
            if step.expect:
                self._await_outputs(step, f"step {index + 1}/{len(plan.steps)}")
            elif not self._spin_until(lambda step=step: any(
                    step.stamp_ns in self.replayed[t] for t in plan.outputs),
                    self.timing.unanswered_wait_s, "replaying"):
                unanswered += 1
        self._spin_until(lambda: False, 0.1, "collecting the last outputs")
        return unanswered, time.monotonic() - t0

    def _publish(self, step: Step) -> None:
        self.driver.publish_clock(step.stamp_ns)
        for m in step.before:
            self.driver.publish(m.topic, m.data)
        self.driver.publish(step.trigger.topic, step.trigger.data)
        for m in step.after:
            self.driver.publish(m.topic, m.data)

    def _await_outputs(self, step: Step, name: str) -> None:
        def done() -> bool:
            return all(step.stamp_ns in self.replayed[t] for t in step.expect)
        timeout = self.timing.step_timeout_s
        deadline = time.monotonic() + timeout
        while not self._spin_until(done, self.timing.republish_s, "replaying"):
            if time.monotonic() > deadline:
                lacking = [t for t in step.expect if step.stamp_ns not in self.replayed[t]]
                raise ReplayError(
                    f"{name} (t = {step.stamp_ns / 1e9:.3f} s): no {', '.join(lacking)} "
                    f"from the nodes within {timeout:.0f} s (logs in {self.logs})")
            self._publish(step)  # a sample lost to a late match: send it again

    def close(self) -> None:
        if self.driver is not None:
            self.driver.close()
        if self.group is not None:
            codes = self.group.stop()
            bad = {k: v for k, v in codes.items() if v not in STOPPED_CLEANLY}
            if bad:
                print(f"replay: node exit codes {bad}", file=sys.stderr)
        self.bag.close()
        if not self.keep_logs and self.logs is not None:
            shutil.rmtree(self.logs, ignore_errors=True)


def run_replay(bag_dir: str | os.PathLike[str], nodes: list[str], *,
               params_files: list[str] | None = None, mode: str = "auto",
               tolerance: float = 1e-9,
               trigger: str = topics.resolve(topics.CHAMBER_PRESSURE),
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
    _check_request(nodes, params_files)
    try:
        bag = open_bag(bag_dir)
    except BagReadError as exc:
        raise ReplayError(str(exc)) from None
    replay = _Replay(bag, nodes, Timing(step_timeout_s, republish_s, unanswered_wait_s,
                                        startup_timeout_s), log)
    try:
        mode = _replay_mode(mode, bag)
        replay.start_nodes(mode, params_files, domain_id, log_dir, node_args)
        replay.connect()
        inputs, outputs = replay.discover(inputs, outputs)
        plan = build_plan(bag, inputs, outputs, mode=mode, trigger=trigger,
                          late_inputs=late_inputs)
        replay.open_topics(plan)
        unanswered, wall_s = replay.run(plan)
        report = compare(plan, replay.replayed, tolerance=tolerance, ignore=ignore_fields,
                         bag=str(bag.path), nodes=nodes, unanswered=unanswered)
        report.wall_s = wall_s
        # a temporary log directory nobody needs after a pass
        replay.keep_logs = bool(log_dir) or not report.passed
        return report
    except BagReadError as exc:  # e.g. a payload that the bag's definitions cannot decode
        raise ReplayError(str(exc)) from None
    finally:
        replay.close()
