"""One experiment on the bench: node processes, matching, start, run, stop.

Shared by ``airbrake bench`` and ``airbrake identify``. Every node runs in its own process
with the command line a user would type (see :mod:`airbrake_ros.runner.processes`), over Fast DDS
on loopback in a private domain. The session

1. starts ``mcap_recorder`` first, then the given nodes;
2. drives the managed nodes (``plant_sim``, ``can_bridge``, the controllers; started
   with ``lifecycle_autostart`` false) through their lifecycle: configure every one, then
   activate them in the order of ``LIFECYCLE_STAGES`` (the estimator, the controllers,
   the valve side; a failed transition fails the session with the node's log);
3. waits until the recorder reports (in ``/diagnostics``) a matched publisher on every
   topic that must be recorded, so that nothing published after the start is lost;
4. makes the experiment's controller the valve side's command owner and arms the valve
   side (its services, doc/safety.md: until then it applies nothing but its safe state);
5. calls the start service (``/plant_sim/start`` in lockstep: the simulator starts the
   clock; in realtime the scenario's own start service);
6. waits until the simulated time (``/clock``) or the wall time reaches the duration;
7. deactivates the managed nodes in the reverse order: the valve side first (its safe
   state), then the controllers go silent, then the estimator; stops the producers
   (SIGINT), lets the recorder drain, stops the recorder, and writes
   ``logs/processes.json``; on Ctrl-C or any failure every process is stopped all the
   same;
8. refuses to call the experiment complete when the recorder died (a process that ends
   unasked fails the session) or its bag lost messages on the way (the recorder writes
   DDS's count into the bag's ``custom_data``: ``recorder.lost_messages``), or valve
   commands are missing by their sequence numbers (a sender the recorder matched late:
   :mod:`airbrake_ros.bag.sequence_gaps`).
"""

from __future__ import annotations

import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from airbrake_ros.bag.reader import BagReadError, load_metadata
from airbrake_ros.bag.sequence_gaps import command_gaps
from airbrake_ros.runner.bench_nodes import (
    CONTAINER,
    CONTAINER_MODULE,
    NodeSpec,
    container_arguments,
    node_arguments,
    recorder_node,
    session_arguments,
    transition_stages,
)
from airbrake_ros.runner.processes import ProcessGroup
from airbrake_ros.system.realtime import RT_PRIORITY_ENV
from airbrake_ros.system.ros_args import namespaced_params_files

if TYPE_CHECKING:
    from airbrake_ros.ros.bench_monitor import BenchMonitor

#: Exit codes of a node stopped on purpose: 0, SIGINT (-2) or 130 (its shell's SIGINT).
STOPPED_CLEANLY = (0, -2, 130)
#: Wall time between two progress lines of a running experiment.
PROGRESS_PERIOD_S = 5.0


class BenchError(RuntimeError):
    pass


@dataclass
class SessionResult:
    wall_s: float
    exit_codes: dict[str, int]
    domain_id: int
    interrupted: bool = False
    #: CPU seconds each process (and ``session``: this one, the monitor) used while the
    #: experiment ran (from the start to the end seen, as ``wall_s``)
    loop_cpu_s: dict[str, float] = field(default_factory=dict)


def choose_domain_id(requested: int | None) -> int:
    if requested is not None:
        return requested
    if os.environ.get("ROS_DOMAIN_ID"):
        return int(os.environ["ROS_DOMAIN_ID"])
    # Fast DDS maps domain ids to ports; 1..101 stay clear of the ephemeral range.
    return random.Random(os.getpid() ^ time.time_ns()).randint(1, 101)


def join_domain(domain_id: int) -> dict[str, str]:
    """The environment of the node processes (private domain, discovery on loopback);
    this process joins the same domain, for its own node."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
               PYTHONUNBUFFERED="1")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "RMW_IMPLEMENTATION")})
    return env


def _wait_for(predicate, timeout_s: float, what: str, spin, group) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        failed = group.failed()
        if failed:
            n = failed[0]
            raise BenchError(f"{n.name} exited with code {n.process.returncode} while "
                             f"waiting for {what}:\n{group.tail(n)}")
        if time.monotonic() > deadline:
            raise BenchError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        spin(0.05)


def run_session(nodes: list[NodeSpec], *, out: Path, bag_dir: Path, params_files: list[str],
                lockstep: bool, duration_s: float, recorded_topics: list[str],
                start_service: str, domain_id: int, valve_owner: str,
                startup_timeout_s: float = 60.0, timeout_factor: float = 20.0,
                recorder_args: list[str] | None = None, namespace: str = "/",
                compose: bool = False, rt_priority: int = 0, valve_side_stops: bool = False,
                log=print) -> SessionResult:
    """Run one experiment with ``valve_owner`` (a ``ValveCommand.controller`` name) in
    command of the valve, every node (and this session's own) in ``namespace``, whose
    services and topics ``start_service`` and ``recorded_topics`` name relative to it;
    raises BenchError on failure (after stopping everything). ``compose``: the nodes in
    one ``bench_container`` process (the recorder in its own). ``rt_priority``: SCHED_FIFO
    at it and locked memory for every node but the recorder (``AIRBRAKE_RT_PRIORITY``).
    ``valve_side_stops`` (lockstep): ``plant_sim`` stops its clock at ``duration_s`` itself
    (its ``lockstep_stop_s``, which the caller sets in its arguments) and the session
    follows its diagnostics: neither ``/clock`` nor any command is delivered to this
    process (doc/performance.md section 8)."""
    # rclpy only now: the CLI and the offline analysis import this module without ROS
    from airbrake_ros.ros.bench_monitor import BenchMonitor

    group = ProcessGroup(out / "logs", join_domain(domain_id))
    if namespace.strip("/"):
        params_files = namespaced_params_files(params_files, out / "logs" / "params")
    monitor = BenchMonitor(namespace=namespace, follow_clock=not valve_side_stops)
    interrupted = False
    error: BenchError | None = None
    wall_s = 0.0
    loop_cpu_s: dict[str, float] = {}
    try:
        _start_processes(group, nodes, bag_dir, params_files, lockstep, recorder_args,
                         namespace, compose, rt_priority)
        t_setup = time.monotonic()
        for transition in ("configure", "activate"):
            _transition_in_stages(monitor, group, nodes, transition, startup_timeout_s)
        _start_experiment(monitor, group, recorded_topics, start_service, valve_owner,
                          startup_timeout_s)
        t_start = time.monotonic()
        cpu_start = _cpu_now(group)
        log(f"bench: all matched after {t_start - t_setup:.1f} s; running")
        if valve_side_stops and lockstep:
            _wait_for_valve_side_end(monitor, group, duration_s, timeout_factor, log)
        else:
            _wait_for_the_end(monitor, group, lockstep, duration_s, timeout_factor,
                              t_start, log)
        wall_s = time.monotonic() - t_start
        cpu_end = _cpu_now(group)
        loop_cpu_s = {k: round(cpu_end[k] - v, 3) for k, v in cpu_start.items()
                      if k in cpu_end}
        # the valve side's safe state first, then the controllers fall silent
        _transition_in_stages(monitor, group, nodes, "deactivate", 10.0)
    except KeyboardInterrupt:
        print("bench: interrupted, stopping every node", file=sys.stderr)
        interrupted = True
    except BenchError as exc:
        error = exc
    finally:
        codes = group.stop([CONTAINER] if compose else [s.name for s in nodes])
        time.sleep(0.3)  # let the recorder drain what the producers sent last
        codes.update(group.stop(["mcap_recorder"], grace_s=15.0))
        monitor.close()
        group.write_manifest(out / "logs" / "processes.json", codes)
    if error is not None:
        raise error
    bad = {k: v for k, v in codes.items() if v not in STOPPED_CLEANLY}
    if bad and not interrupted:
        raise BenchError(f"processes ended with errors: {bad} (logs in {out / 'logs'})")
    if not interrupted:
        check_recording(bag_dir)
    return SessionResult(wall_s=wall_s, exit_codes=codes, domain_id=domain_id,
                         interrupted=interrupted, loop_cpu_s=loop_cpu_s)


def _cpu_now(group: ProcessGroup) -> dict[str, float]:
    """CPU seconds so far of every node process and of this session's own process."""
    return {**group.cpu_s(), "session": time.process_time()}


def _start_processes(group: ProcessGroup, nodes: list[NodeSpec], bag_dir: Path,
                     params_files: list[str], lockstep: bool,
                     recorder_args: list[str] | None, namespace: str,
                     compose: bool = False, rt_priority: int = 0) -> None:
    """The recorder first, then the nodes, each with the arguments of
    :func:`~airbrake_ros.runner.bench_nodes.node_arguments` (``compose``: all of them in
    one container process)."""
    recorder = recorder_node(bag_dir, recorder_args or (), namespace)
    loop_env = dict(group.env, **{RT_PRIORITY_ENV: str(rt_priority)}) if rt_priority \
        else None
    for spec in [recorder] + ([] if compose else nodes):
        group.start(spec.name, spec.executable,
                    node_arguments(spec, params_files, lockstep, namespace)
                    + session_arguments(spec), env=None if spec is recorder else loop_env)
    if compose:
        group.start_module(CONTAINER, CONTAINER_MODULE,
                           container_arguments(nodes, params_files, lockstep, namespace),
                           env=loop_env)


def _transition_in_stages(monitor: BenchMonitor, group: ProcessGroup,
                          nodes: list[NodeSpec], transition: str, timeout_s: float) -> None:
    """``transition`` of the managed nodes, stage after stage (``transition_stages``)."""
    for stage in transition_stages([s.executable for s in nodes], transition):
        _transition(monitor, group, [s for s in nodes if s.executable in stage],
                    transition, timeout_s)


def _transition(monitor: BenchMonitor, group: ProcessGroup, specs: list[NodeSpec],
                transition: str, timeout_s: float) -> None:
    """``transition`` of every managed node in ``specs`` (requested of all, then the
    answers awaited); a refused or failed one is a BenchError with the node's log."""
    pending = []
    for spec in specs:
        service, request, srv_type = monitor.lifecycle_request(spec.executable, transition)
        _wait_for(lambda: monitor.service_ready(service, srv_type), timeout_s,
                  f"the {service} service", monitor.spin, group)
        pending.append((spec, monitor.call(service, request, srv_type)))
    for spec, future in pending:
        _wait_for(future.done, timeout_s, f"{spec.name} to {transition}", monitor.spin,
                  group)
        if not future.result().success:
            node = next(n for n in group.nodes if n.name in (spec.name, CONTAINER))
            raise BenchError(f"{spec.name} failed to {transition}:\n{group.tail(node)}")


def check_recording(bag_dir: Path) -> None:
    """A closed bag that lost nothing on the way, or a :class:`BenchError` that says so."""
    try:
        custom = load_metadata(bag_dir).get("custom_data") or {}
    except BagReadError as exc:
        raise BenchError(f"the recording is not complete: {exc}") from None
    lost = int(custom.get("recorder.lost_messages", "0") or 0)
    if lost:
        raise BenchError(
            f"the bag lost {lost} messages on the way to the recorder "
            f"({custom.get('recorder.lost_by_topic', '')}): the experiment is not complete "
            f"(the bag stays in {bag_dir})")
    gaps = command_gaps(bag_dir)
    if gaps.missing:
        raise BenchError(
            f"the bag is missing {gaps.missing} valve commands by their sequence numbers "
            f"({gaps.describe()}; a sender the recorder had not matched yet, which DDS "
            f"does not count as lost): the experiment is not complete (the bag stays in "
            f"{bag_dir})")


def _call(monitor: BenchMonitor, group: ProcessGroup, service: str, request, srv_type,
          startup_timeout_s: float):
    """Call a service once it is there; its response."""
    _wait_for(lambda: monitor.service_ready(service, srv_type), startup_timeout_s,
              f"the {service} service", monitor.spin, group)
    future = monitor.call(service, request, srv_type)
    _wait_for(future.done, 10.0, f"the {service} service to answer", monitor.spin, group)
    return future.result()


def _start_experiment(monitor: BenchMonitor, group: ProcessGroup, recorded_topics: list[str],
                      start_service: str, valve_owner: str, startup_timeout_s: float) -> None:
    """Once the recorder has matched every topic: the owner, arming, the start service."""
    _wait_for(lambda: monitor.recorder_matched(recorded_topics), startup_timeout_s,
              "every node to start and the recorder to match every topic", monitor.spin,
              group)
    switched = _call(monitor, group, *monitor.valve_owner_request(valve_owner),
                     startup_timeout_s)
    if not switched.ok:
        raise BenchError(f"the valve side refused {valve_owner} as owner: {switched.message}")
    armed = _call(monitor, group, *monitor.valve_arm_request(True), startup_timeout_s)
    if not armed.success:
        raise BenchError(f"the valve side refused to arm: {armed.message}")
    # the owner's state reaches the controller on a topic of its own: started before it
    # arrived, a loaded machine answered the first samples with the safe command (a
    # lockstep run then differed from the twin; an identification's PRBS slipped a sample)
    _wait_for(lambda: monitor.in_command(valve_owner), startup_timeout_s,
              f"{valve_owner} to know it is in command of the valve", monitor.spin, group)
    _call(monitor, group, start_service, None, None, startup_timeout_s)


#: How long a lockstep session waits for the command that answers the last sample.
LAST_ANSWER_TIMEOUT_S = 5.0


def _wait_for_the_end(monitor: BenchMonitor, group: ProcessGroup, lockstep: bool,
                      duration_s: float, timeout_factor: float, t_start: float,
                      log=print) -> None:
    """Until the scenario's end, logging the progress every PROGRESS_PERIOD_S of wall
    time."""
    def elapsed_s() -> float:
        return monitor.clock_s if lockstep else time.monotonic() - t_start
    next_report = [time.monotonic() + PROGRESS_PERIOD_S]

    def spin(timeout_s: float) -> None:
        monitor.spin(timeout_s)
        if time.monotonic() >= next_report[0] and duration_s > 0:
            next_report[0] += PROGRESS_PERIOD_S
            done = min(max(elapsed_s(), 0.0), duration_s)
            log(f"bench: {100.0 * done / duration_s:3.0f} % ({done:.1f} of "
                f"{duration_s:.1f} s {'simulated' if lockstep else 'run'})")
    if lockstep:
        _wait_for(lambda: monitor.clock_s >= duration_s, timeout_factor * duration_s + 60.0,
                  f"simulated time to reach {duration_s:.1f} s", spin, group)
        # ... and the last sample answered before the valve side is deactivated: stopped
        # at once, the bench ended on a safe command where the twin has the law's
        last_sample_s = monitor.clock_s
        try:
            _wait_for(lambda: monitor.last_command_s >= last_sample_s - 1e-9,
                      LAST_ANSWER_TIMEOUT_S, "the last sample's command", spin, group)
        except BenchError:
            log(f"bench: no command answered the last sample ({last_sample_s:.2f} s) "
                f"within {LAST_ANSWER_TIMEOUT_S:.0f} s; stopping all the same")
    else:
        _wait_for(lambda: time.monotonic() - t_start >= duration_s + 0.5,
                  duration_s + 60.0, "the scenario to end", spin, group)


def _wait_for_valve_side_end(monitor: BenchMonitor, group: ProcessGroup, duration_s: float,
                             timeout_factor: float, log=print) -> None:
    """Until the valve side says that its lockstep clock stopped at its end (the command of
    its last sample applied), logging its simulated time every PROGRESS_PERIOD_S."""
    next_report = [time.monotonic() + PROGRESS_PERIOD_S]

    def spin(timeout_s: float) -> None:
        monitor.spin(timeout_s)
        if time.monotonic() >= next_report[0] and duration_s > 0:
            next_report[0] += PROGRESS_PERIOD_S
            done = min(max(monitor.valve_side_sim_s, 0.0), duration_s)
            log(f"bench: {100.0 * done / duration_s:3.0f} % ({done:.1f} of "
                f"{duration_s:.1f} s simulated)")
    _wait_for(lambda: monitor.lockstep_finished, timeout_factor * duration_s + 60.0,
              f"the valve side to reach {duration_s:.1f} s of simulated time", spin, group)
