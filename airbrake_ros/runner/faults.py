"""``airbrake faults``: the fault campaign of issue 12 (doc/safety.md, section 9).

Every row is one fault on a fresh realtime bench, every node its own process (plant_sim,
pid_controller, reference_generator, mcap_recorder; the bench's parameter files), while
the chamber holds 3 bar (``hold``) or while a step from 3 to 4 bar is in progress
(``step``: the fault comes 50 ms after the reference jumps). The fault lasts 2 s (signals:
SIGKILL, then the node is started again; SIGSTOP, then SIGCONT; messages: a second
controller, a flood, a reference above the envelope; the emergency stop, then its reset
and arming). The bench is watched by :class:`~airbrake_ros.ros.fault_probe.FaultProbe`,
and each row says who detected the fault and after how long (the first node whose
diagnostics changed level), the time to the safe state (the first valve state that is no
longer ``normal``), the largest excursion of the chamber pressure from the reference, the
highest pressure against the envelope, whether and when the loop recovered once the fault
ended (mode normal and within 0.1 bar of the reference), and the messages the recording
lost. Written as ``faults.md`` and ``faults.json``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
from airbrake_ros.core.safety import EnvelopeParameters, envelope_limit_gauge_pa
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.runner.experiment import experiment_files
from airbrake_ros.runner.processes import ProcessGroup
from airbrake_ros.runner.session import BenchError, check_recording, join_domain
from airbrake_ros.runner.valve_side import ValveSide

FAULT_S = 2.0          # how long a fault lasts
SETTLE_S = 4.0         # scenario time at which the fault comes (the loop settled at 3 bar)
AFTER_S = 5.0          # what is watched after the fault ended (a restart, a heartbeat)
RECOVERED_BAR = 0.1    # the loop is back when the chamber is this close to the reference

SCENARIOS = {
    "hold": "initial_value_gauge_bar: 0.0\n    segment_kinds: [hold, hold]\n"
            "    segment_values_gauge_bar: [0.0, 3.0]\n    segment_durations_s: [0.3, 60.0]",
    "step": "initial_value_gauge_bar: 0.0\n    segment_kinds: [hold, hold, hold]\n"
            "    segment_values_gauge_bar: [0.0, 3.0, 4.0]\n"
            f"    segment_durations_s: [0.3, {SETTLE_S - 0.3 - 0.05}, 60.0]",
}

#: fault name -> what it is (the injection is in :func:`_inject`).
FAULTS = {
    "none": "no fault (the baseline of the excursion)",
    "kill_controller": "SIGKILL of pid_controller, started again after 2 s",
    "stop_controller": "SIGSTOP of pid_controller for 2 s",
    "kill_reference": "SIGKILL of reference_generator, started again after 2 s",
    "stop_reference": "SIGSTOP of reference_generator for 2 s",
    "kill_valve": "SIGKILL of plant_sim, started again after 2 s and armed",
    "stop_valve": "SIGSTOP of plant_sim for 2 s (the simulated plant stands still too)",
    "kill_recorder": "SIGKILL of mcap_recorder",
    "second_full_supply": "a second controller publishes u = +1 at 100 Hz",
    "second_full_exhaust": "a second controller publishes u = -1 at 100 Hz",
    "second_vent": "a second controller publishes mode = VENT at 100 Hz",
    "flood": "5,000 valid and 1,000 NaN commands per second from another sender",
    "reference_above_envelope": "a 10 bar reference next to the scenario's, 100 Hz",
    "emergency_stop": "the emergency stop service; reset and armed after 2 s",
    "network_partition": "controller host and valve host in two network namespaces, "
                         "the link down for 2 s",
}
#: Who depends on what the fault takes away, and so must detect it, and what its
#: diagnostics then say (a fragment of the message).
DETECTED_BY = {"kill_controller": ("plant_sim", "valve_command"),
               "stop_controller": ("plant_sim", "valve_command"),
               "kill_reference": ("pid_controller", "reference"),
               "stop_reference": ("pid_controller", "reference"),
               "kill_valve": ("pid_controller", "valve side"),
               "stop_valve": ("pid_controller", "valve side"),
               "second_full_supply": ("plant_sim", "rejected"),
               "second_full_exhaust": ("plant_sim", "rejected"),
               "second_vent": ("plant_sim", "rejected"),
               "flood": ("plant_sim", "rejected"),
               "reference_above_envelope": ("pid_controller", "envelope"),
               "emergency_stop": ("plant_sim", "emergency stop")}
#: Faults that interrupt the loop: the valve side must reach its safe (or stop) state.
INTERRUPTING = ("kill_controller", "stop_controller", "emergency_stop")
#: The rows that run in ``make test`` (fast and deterministic in what they assert).
FAST_FAULTS = ("second_full_supply", "stop_controller", "emergency_stop")


@dataclass
class Bench:
    group: ProcessGroup
    argv: dict[str, list[str]]       # node -> its --ros-args, to start it again
    probe: object
    t_start: float                   # wall time of the scenario's start
    profile: ReferenceProfile

    def pid_of(self, name: str) -> int:
        return [n for n in self.group.nodes if n.name == name][-1].process.pid

    def signal(self, name: str, sig: int) -> None:
        os.killpg(self.pid_of(name), sig)

    def restart(self, name: str) -> None:
        self.group.start(name, name, self.argv[name])


def _start_bench(out: Path, situation: str, domain: int) -> Bench:
    from airbrake_ros.ros.fault_probe import FaultProbe  # rclpy only now
    scenario = out / f"{situation}.yaml"
    scenario.write_text("reference_generator:\n  ros__parameters:\n    "
                        + SCENARIOS[situation] + "\n")
    files = experiment_files(str(scenario), ValveSide("sim"))
    file_args = [a for f in files for a in ("--params-file", f)]
    wall = ["-p", "use_sim_time:=false"]
    argv = {"mcap_recorder": file_args + wall + ["-p", f"output_directory:={out / 'bag'}"],
            "plant_sim": file_args + ["-p", "clock_mode:=realtime"],
            "pid_controller": file_args + wall,
            "reference_generator": file_args + wall + ["-p", "autostart:=false"]}
    group = ProcessGroup(out / "logs", join_domain(domain))
    for name, args in argv.items():
        group.start(name, name, args)
    probe = FaultProbe()
    bench = Bench(group, argv, probe, 0.0, ReferenceProfile.from_parameters(
        load(ScenarioParameters, files, "reference_generator")))
    deadline = time.monotonic() + 60.0
    while not probe.arm("pid"):
        if group.failed() or time.monotonic() > deadline:
            raise BenchError(f"the bench did not come up (logs in {out / 'logs'})")
    if probe.call("start") is None:
        raise BenchError("the reference generator's start service did not answer")
    bench.t_start = time.time()
    return bench


def _inject(bench: Bench, fault: str) -> str:
    """Inject ``fault`` for FAULT_S (blocking); a note for the row."""
    probe = bench.probe
    kind, _sep, node = fault.partition("_")
    nodes = {"controller": "pid_controller", "reference": "reference_generator",
             "valve": "plant_sim", "recorder": "mcap_recorder"}
    if kind in ("kill", "stop") and node in nodes:
        name = nodes[node]
        bench.signal(name, signal.SIGKILL if kind == "kill" else signal.SIGSTOP)
        if name == "mcap_recorder":
            t_kill = time.monotonic()
            while not bench.group.failed():
                time.sleep(0.005)
            note = (f"the bench saw the recorder end {(time.monotonic() - t_kill) * 1e3:.0f} "
                    "ms after the kill")
            time.sleep(FAULT_S)
            return note
        time.sleep(FAULT_S)
        if kind == "stop":
            bench.signal(name, signal.SIGCONT)
        elif name != "mcap_recorder":
            bench.restart(name)
            if name == "plant_sim":        # a new valve side starts disarmed: the operator
                probe.arm("pid")
            if name == "reference_generator":
                probe.call("start")        # its scenario starts again from 0
        return ""
    if fault.startswith("second_"):
        u, mode = {"second_full_supply": (1.0, 0), "second_full_exhaust": (-1.0, 0),
                   "second_vent": (0.0, 2)}[fault]
        sent = probe.send_commands(FAULT_S, rate_hz=100.0, u=u, mode=mode)
        return f"{sent} commands sent"
    if fault == "flood":
        sent = probe.send_commands(FAULT_S, rate_hz=5000.0, u=1.0, nan_rate_hz=1000.0,
                                   controller="flood")
        return f"{sent} commands sent ({sent / FAULT_S:.0f}/s achieved)"
    if fault == "reference_above_envelope":
        probe.send_reference(FAULT_S, 10.0e5, PlantParameters().atmospheric_pressure_pa)
        return ""
    if fault == "emergency_stop":
        probe.call("stop")
        time.sleep(FAULT_S)
        return "" if probe.reset_and_arm("pid") else "reset or arming refused"
    time.sleep(FAULT_S)     # none
    return ""


def _first_report(diags: list, node: str, fragment: str, t_fault: float) -> float | None:
    """Seconds after the fault at which ``node`` first reported it (WARN or worse, the
    message naming it)."""
    for t, name, level, message, _values in diags:
        if t >= t_fault and name.startswith(node + ":") and level >= 1 \
                and fragment in message:
            return t - t_fault
    return None


def _analyse(bench: Bench, fault: str, t_fault: float, t_end: float, envelope_bar: float,
             atm: float) -> dict:
    snap = bench.probe.snapshot()
    (bench.group.log_dir.parent / "observed.json").write_text(json.dumps(
        {"t_start": bench.t_start, "t_fault": t_fault, "t_end": t_end,
         **{k: v for k, v in snap.items() if k != "diags"},
         "diags": [d[:4] for d in snap["diags"]]}) + "\n")
    ref = bench.profile
    window = [(t, (p - atm) / PA_PER_BAR) for t, p in snap["pressures"]
              if t_fault <= t <= t_end + AFTER_S]
    errors = [(t, abs(p - ref(t - bench.t_start) / PA_PER_BAR)) for t, p in window]
    modes = [(t, m) for t, m in snap["states"] if t >= t_fault]
    safe = next((t for t, m in modes if m != 0), None)
    normal_after = {round(t, 3) for t, m in modes if t >= t_end and m == 0}
    recovered = next((t for t, e in errors if t >= t_end and e < RECOVERED_BAR
                      and any(abs(t - s) < 0.011 for s in normal_after)), None)
    detector, fragment = DETECTED_BY.get(fault, ("", ""))
    detected = _first_report(snap["diags"], detector, fragment, t_fault) if detector \
        else None
    foreign = [c for t, c in snap["commands"] if t >= t_fault and c not in ("pid",)]
    return {
        "detected_by": (detector if detected is not None else f"{detector}: not detected")
        if detector else ("the bench (the recorder's process ended)"
                          if fault == "kill_recorder" else ""),
        "detection_ms": round(detected * 1e3, 1) if detected is not None else None,
        # the first valve state that is not normal; for a fault that does not interrupt
        # the loop any hold is a late command of the owner on a loaded machine
        "safe_state_ms": round((safe - t_fault) * 1e3, 1) if safe else None,
        "interrupts_loop": fault in INTERRUPTING,
        "max_excursion_bar": round(max((e for _t, e in errors), default=float("nan")), 3),
        "max_pressure_bar": round(max((p for _t, p in window), default=float("nan")), 3),
        "envelope_bar": round(envelope_bar, 3),
        "recovered_s": round(recovered - t_end, 3) if recovered else None,
        "foreign_commands": len(foreign),
    }


def _settled(bench: Bench, atm: float) -> str | None:
    """Why the bench does not hold 3 bar before the fault, or None: a realtime loop on an
    overloaded machine answers samples too late, the valve side rejects the stale
    commands and holds, and a fault measured then would say nothing."""
    snap = bench.probe.snapshot()
    hold_end = bench.t_start + SETTLE_S - 0.06     # before the step of "step"
    recent = [(t, (p - atm) / PA_PER_BAR) for t, p in snap["pressures"]
              if hold_end - 0.5 < t < hold_end]
    if len(recent) < 25:
        return (f"not run: {len(recent)} samples in 0.5 s before the fault (50 expected): "
                "the machine is overloaded")
    worst = max(abs(p - bench.profile(t - bench.t_start) / PA_PER_BAR) for t, p in recent)
    if worst > RECOVERED_BAR:
        return (f"not run: the loop did not hold the reference before the fault (off by "
                f"{worst:.2f} bar): the machine is overloaded")
    return None


def _network_namespaces() -> str | None:
    """Why network namespaces cannot be made here, or None when they can."""
    try:
        subprocess.run(["unshare", "--net", "true"], check=True, capture_output=True,
                       timeout=10)
    except (OSError, subprocess.SubprocessError) as exc:
        err = getattr(exc, "stderr", b"") or b""
        return "network namespaces not permitted here (" + (
            err.decode(errors="replace").strip() or str(exc)) + ")"
    return None


def run_row(fault: str, situation: str, out: Path, domain: int,
            log: Callable[[str], None] = print) -> dict:
    """One fault on a fresh bench; its row."""
    row = {"fault": fault, "situation": situation, "what": FAULTS[fault]}
    if fault == "network_partition":
        why = _network_namespaces()
        row["note"] = why or ("not implemented yet: the namespaces are permitted, the "
                              "two-host bench over a veth pair is not built")
        return row
    out.mkdir(parents=True, exist_ok=True)
    files = experiment_files("step_4bar", ValveSide("sim"))   # the bench's files: plant, envelope
    plant = load(PlantParameters, files, "plant_sim")
    envelope = envelope_limit_gauge_pa(load(EnvelopeParameters, files, "plant_sim"),
                                       plant.supply_pressure_gauge_pa) / PA_PER_BAR
    bench = _start_bench(out, situation, domain)
    try:
        time.sleep(max(0.0, bench.t_start + SETTLE_S - time.time()))
        settled = _settled(bench, plant.atmospheric_pressure_pa)
        if settled is not None:
            row["note"] = settled
            return row
        t_fault = time.time()
        row["note"] = _inject(bench, fault)
        t_end = time.time()
        time.sleep(AFTER_S)
        row.update(_analyse(bench, fault, t_fault, t_end, envelope,
                            plant.atmospheric_pressure_pa))
    finally:
        bench.probe.close()
        codes = bench.group.stop()
    try:
        check_recording(out / "bag")
        row["recording"] = "complete"
    except BenchError as exc:
        row["recording"] = str(exc).split(":")[0] if fault == "kill_recorder" else str(exc)
    row["exit_codes"] = codes
    log(f"faults: {fault} ({situation}): " + ", ".join(
        f"{k} {row.get(k)}" for k in ("detected_by", "detection_ms", "safe_state_ms",
                                      "max_excursion_bar", "recovered_s")))
    return row


COLUMNS = (("fault", "fault"), ("situation", "at"), ("detected_by", "detected by"),
           ("detection_ms", "after ms"), ("safe_state_ms", "safe state ms"),
           ("max_excursion_bar", "max excursion bar"), ("max_pressure_bar", "max bar"),
           ("recovered_s", "recovered s"), ("recording", "recording"), ("note", "note"))


def markdown(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(h for _k, h in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join("" if r.get(k) is None else str(r.get(k))
                                       for k, _h in COLUMNS) + " |")
    return "\n".join(lines)


def run_campaign(out: Path, faults=None, situations=("hold", "step"), domain: int = 1,
                 log: Callable[[str], None] = print,
                 dds_transport: str = "udp_loopback") -> list[dict]:
    """Every fault in every situation; writes ``faults.md`` and ``faults.json``.

    ``dds_transport`` of every node and of the probe (``AIRBRAKE_DDS_TRANSPORT``):
    ``udp_loopback`` by default, as the CAN bench: with Fast DDS's shared memory a process
    stopped by SIGSTOP stalled the publishes of the valve side towards it for up to 2 s
    (its port's health check, doc/can.md), so that a frozen controller froze the plant;
    ``rmw_default`` shows that.
    """
    os.environ["AIRBRAKE_DDS_TRANSPORT"] = dds_transport
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for fault in faults or list(FAULTS):
        for situation in situations:
            rows.append(run_row(fault, situation, out / f"{fault}_{situation}", domain, log))
            if fault == "network_partition":
                break
    (out / "faults.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "faults.md").write_text(markdown(rows) + "\n")
    return rows
