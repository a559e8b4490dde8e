"""One experiment on the bench: node processes, matching, start, run, stop.

Shared by ``airbrake bench`` and ``airbrake identify``. Every node runs in its own process
with the command line a user would type (see :mod:`airbrake_ros.runner.processes`), over Fast DDS
on loopback in a private domain. The session

1. starts ``mcap_recorder`` first, then the given nodes;
2. waits until the recorder reports (in ``/diagnostics``) a matched publisher on every
   topic that must be recorded, so that nothing published after the start is lost;
3. calls the start service (``/plant_sim/start`` in lockstep: the simulator starts the
   clock; in realtime the scenario's own start service);
4. waits until the simulated time (``/clock``) or the wall time reaches the duration;
5. stops the producers (SIGINT), lets the recorder drain, stops the recorder, and writes
   ``logs/processes.json``; on Ctrl-C or any failure every process is stopped all the same.
"""

from __future__ import annotations

import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


class BenchError(RuntimeError):
    pass


@dataclass
class NodeSpec:
    """A node process: ``name`` (its log and manifest name), executable, extra --ros-args."""

    name: str
    executable: str
    ros_args: list[str] = field(default_factory=list)


@dataclass
class SessionResult:
    wall_s: float
    exit_codes: dict[str, int]
    domain_id: int
    interrupted: bool = False


def choose_domain_id(requested: int | None) -> int:
    if requested is not None:
        return requested
    if os.environ.get("ROS_DOMAIN_ID"):
        return int(os.environ["ROS_DOMAIN_ID"])
    # Fast DDS maps domain ids to ports; 1..101 stay clear of the ephemeral range.
    return random.Random(os.getpid() ^ time.time_ns()).randint(1, 101)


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
                start_service: str, domain_id: int, startup_timeout_s: float = 60.0,
                timeout_factor: float = 20.0, recorder_args: list[str] | None = None,
                log=print) -> SessionResult:
    """Run one experiment; raises BenchError on failure (after stopping everything)."""
    from airbrake_ros.runner.processes import ProcessGroup

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
               PYTHONUNBUFFERED="1")
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE",
                                           "RMW_IMPLEMENTATION")})
    files_args: list[str] = []
    for f in params_files:
        files_args += ["--params-file", str(f)]
    sim_time = ["-p", f"use_sim_time:={'true' if lockstep else 'false'}"]

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import Trigger

    group = ProcessGroup(out / "logs", env)
    rclpy.init(args=[])
    node = rclpy.create_node("airbrake_bench")
    state = {"clock_s": -1.0, "recorder": {}}

    def on_clock(msg):
        state["clock_s"] = msg.clock.sec + msg.clock.nanosec * 1e-9

    def on_diag(msg):
        for status in msg.status:
            if status.name.startswith("mcap_recorder"):
                state["recorder"] = {kv.key: kv.value for kv in status.values}

    node.create_subscription(Clock, "/clock", on_clock, 100)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)

    def spin(timeout_s):
        rclpy.spin_once(node, timeout_sec=timeout_s)

    def recorder_ready():
        rec = state["recorder"]
        return all(int(rec.get(f"matched_publishers:{t}", "0")) >= 1
                   for t in recorded_topics)

    interrupted = False
    error: BenchError | None = None
    wall_s = 0.0
    try:
        group.start("mcap_recorder", "mcap_recorder", files_args + sim_time + [
            "-p", f"output_directory:={bag_dir}"] + (recorder_args or []))
        for spec in nodes:
            uses_clock = [] if spec.executable == "plant_sim" else sim_time
            group.start(spec.name, spec.executable, files_args + uses_clock + spec.ros_args)
        t_setup = time.monotonic()
        _wait_for(recorder_ready, startup_timeout_s,
                  "every node to start and the recorder to match every topic", spin, group)
        client = node.create_client(Trigger, start_service)
        _wait_for(client.service_is_ready, startup_timeout_s,
                  f"the {start_service} service", spin, group)
        future = client.call_async(Trigger.Request())
        _wait_for(future.done, 10.0, f"the {start_service} service to answer", spin, group)
        t_start = time.monotonic()
        log(f"bench: all matched after {t_start - t_setup:.1f} s; running")
        if lockstep:
            _wait_for(lambda: state["clock_s"] >= duration_s,
                      timeout_factor * duration_s + 60.0,
                      f"simulated time to reach {duration_s:.1f} s", spin, group)
        else:
            _wait_for(lambda: time.monotonic() - t_start >= duration_s + 0.5,
                      duration_s + 60.0, "the scenario to end", spin, group)
        wall_s = time.monotonic() - t_start
    except KeyboardInterrupt:
        print("bench: interrupted, stopping every node", file=sys.stderr)
        interrupted = True
    except BenchError as exc:
        error = exc
    finally:
        codes = group.stop([s.name for s in nodes])
        time.sleep(0.3)  # let the recorder drain what the producers sent last
        codes.update(group.stop(["mcap_recorder"], grace_s=15.0))
        node.destroy_node()
        rclpy.try_shutdown()
        group.write_manifest(out / "logs" / "processes.json", codes)
    if error is not None:
        raise error
    result = SessionResult(wall_s=wall_s, exit_codes=codes, domain_id=domain_id,
                           interrupted=interrupted)
    bad = {k: v for k, v in codes.items() if v not in (0, -2, 130)}
    if bad and not interrupted:
        raise BenchError(f"processes ended with errors: {bad} (logs in {out / 'logs'})")
    return result
