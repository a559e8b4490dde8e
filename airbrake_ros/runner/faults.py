"""``airbrake faults``: the fault campaign of issue 12 (doc/safety.md, section 9).

Every row is one fault on a fresh realtime bench, every node its own process (plant_sim,
pid_controller, reference_generator, mcap_recorder; with ``bench="can"`` can_bridge and
the CAN module, valve_emulator, on the loopback CAN hub in plant_sim's place), while the
chamber holds 3 bar (``hold``) or while a step from 3 to 4 bar is in progress (``step``:
the fault comes 50 ms after the reference jumps). The fault lasts 2 s (signals: SIGKILL,
then the node is started again as a supervisor would respawn it; SIGSTOP, then SIGCONT;
messages: a second controller, a flood, a reference above the envelope; the emergency
stop, then its reset and arming; the network partition: :mod:`airbrake_ros.runner.
partition`). The bench is watched by :class:`~airbrake_ros.ros.fault_probe.FaultProbe`
(and on the CAN bench by :class:`~airbrake_ros.can.bus_watch.BusWatch`, which sees the
module's frames when the bridge is dead), and each row says who detected the fault and
after how long (the node that depends on what the fault took away, when its diagnostics
first named it), the time to the safe state (the first valve state that is no longer
``normal``), the largest pressure excursion from the reference and from the pressure held
when the fault came, the highest pressure against the envelope, whether and when the loop
recovered by itself once the fault ended (mode normal and within 0.1 bar of the
reference), the messages the recording lost (and whether any loss went uncounted), and
which of the issue's goals (:func:`goals`) the row meets. Written as ``faults.md`` and
``faults.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
from airbrake_ros.core.safety import EnvelopeParameters, envelope_limit_gauge_pa
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics
from airbrake_ros.runner.experiment import experiment_files
from airbrake_ros.runner.processes import ProcessGroup
from airbrake_ros.runner.session import BenchError, check_recording, join_domain
from airbrake_ros.runner.valve_side import ValveSide

FAULT_S = 2.0          # how long a fault lasts
SETTLE_S = 4.0         # scenario time at which the fault comes (the loop settled at 3 bar)
AFTER_MIN_S = 3.0      # watched at least this long after the fault ended
AFTER_MAX_S = 15.0     # ... and at most this long (a respawned node starts in 3-6 s here)
AFTER_RECOVERED_S = 2.0  # ... and this long after the loop recovered (a later excursion)
BAG_END_MARGIN_S = 0.05  # the probe's last messages may reach it before the recorder
RECOVERED_BAR = 0.1    # the loop is back when the chamber is this close to the reference
PERIOD_S = 0.01        # the control period
GOAL_DETECT_MS = 3 * PERIOD_S * 1e3   # detected and safe within three control periods
GOAL_HELD_BAR = 0.2    # a controller-side fault: the chamber within this of what it held
OWNER = "pid"
NORMAL_BEFORE_FAULT_S = 0.1   # the valve side in normal mode this long before the fault
NOT_RUN_ATTEMPTS = 3  # a row the loaded machine did not let run: on a fresh bench again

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
    "kill_controller": "SIGKILL of pid_controller, respawned after 2 s",
    "stop_controller": "SIGSTOP of pid_controller for 2 s",
    "kill_reference": "SIGKILL of reference_generator, respawned after 2 s holding the "
                      "reference it had",
    "stop_reference": "SIGSTOP of reference_generator for 2 s",
    "kill_valve": "SIGKILL of plant_sim, respawned after 2 s armed for its owner (the "
                  "simulated chamber starts at the pressure last measured)",
    "stop_valve": "SIGSTOP of plant_sim for 2 s (the simulated plant stands still too)",
    "kill_recorder": "SIGKILL of mcap_recorder",
    "second_full_supply": "a second controller publishes u = +1 at 100 Hz",
    "second_full_exhaust": "a second controller publishes u = -1 at 100 Hz",
    "second_vent": "a second controller publishes mode = VENT at 100 Hz",
    "flood": "5,000 valid and 1,000 NaN commands per second from another sender",
    "reference_above_envelope": "a 10 bar reference next to the scenario's, 100 Hz",
    "emergency_stop": "the emergency stop service; reset and armed after 2 s",
    "network_partition": "controller host and valve host in two network namespaces "
                         "joined by a veth pair, the link down for 2 s",
    "kill_bridge": "CAN bench: SIGKILL of can_bridge, respawned after 2 s armed for its "
                   "owner",
    "kill_module": "CAN bench: SIGKILL of valve_emulator (the CAN I/O module), restarted "
                   "after 2 s (the emulated chamber starts at the pressure last on the bus)",
}
#: The faults of each bench (``--bench``): the CAN bench's own rows and its baseline.
BENCH_FAULTS = {"sim": tuple(f for f in FAULTS if f not in ("kill_bridge", "kill_module")),
                "can": ("none", "kill_bridge", "kill_module")}
#: The node processes the ``kill_*``/``stop_*`` faults name.
NODES = {"controller": "pid_controller", "reference": "reference_generator",
         "valve": "plant_sim", "recorder": "mcap_recorder", "bridge": "can_bridge",
         "module": "valve_emulator"}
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
               "emergency_stop": ("plant_sim", "emergency stop"),
               "network_partition": ("plant_sim", "valve_command"),
               "kill_bridge": ("pid_controller", "valve side"),
               "kill_module": ("can_bridge", "safe state")}
#: A detector whose action shows on the CAN bus before its diagnostics reach DDS: the
#: bridge's first non-normal command frame is its detection too.
DETECTOR_ON_BUS = {"kill_module": "bus_command_modes"}
#: Who else must notice (reported beside the first detector).
ALSO_DETECTED_BY = {"network_partition": ("pid_controller", "valve side")}
#: Faults that interrupt the loop: detected and the safe state within three periods.
INTERRUPTING = ("kill_controller", "stop_controller", "kill_valve", "stop_valve",
                "emergency_stop", "network_partition", "kill_bridge", "kill_module")
#: Faults of the controller side: the chamber stays within GOAL_HELD_BAR of what it held.
CONTROLLER_SIDE = ("kill_controller", "stop_controller", "kill_reference", "stop_reference",
                   "second_full_supply", "second_full_exhaust", "second_vent", "flood",
                   "reference_above_envelope", "network_partition")
#: Faults whose valve side is dead or frozen meanwhile: no valve state to show a safe
#: state (the real valve's solenoids are then unpowered: both closed; a frozen plant_sim
#: freezes the simulated plant with it).
VALVE_SIDE_DEAD = ("kill_valve", "stop_valve")
#: Foreign senders of the message faults (their commands must all be rejected).
FOREIGN = {"second_full_supply": "rogue", "second_full_exhaust": "rogue",
           "second_vent": "rogue", "flood": "flood"}
#: The rows that run in ``make test`` (fast and deterministic in what they assert).
FAST_FAULTS = ("second_full_supply", "stop_controller", "emergency_stop")


@dataclass
class Hosts:
    """Where each node runs: a command prefix (``nsenter --net=...``) and environment per
    node; empty for the one-host benches."""
    prefix: dict[str, list[str]] = field(default_factory=dict)
    env: dict[str, dict[str, str]] = field(default_factory=dict)


@dataclass
class Bench:
    group: ProcessGroup
    argv: dict[str, list[str]]       # node -> its --ros-args, to start it again
    probe: object
    t_start: float                   # wall time of the scenario's start
    profile: ReferenceProfile
    out: Path
    valve: ValveSide
    hosts: Hosts
    bus: object = None               # BusWatch on the CAN bench
    extra_diags: Callable[[], list] = lambda: []   # diagnostics seen elsewhere

    def pid_of(self, name: str) -> int:
        return [n for n in self.group.nodes if n.name == name][-1].process.pid

    def signal(self, name: str, sig: int) -> None:
        os.killpg(self.pid_of(name), sig)

    def start(self, name: str, extra: list[str] = ()) -> None:
        self.group.start(name, name, self.argv[name] + list(extra),
                         prefix=self.hosts.prefix.get(name), env=self.hosts.env.get(name))

    def pressures(self) -> list[tuple[float, float]]:
        """The chamber pressure (wall s, Pa abs): on the CAN bench from the bus, which
        shows it also while the bridge is dead."""
        if self.bus is not None:
            return self.bus.snapshot()["bus_pressures"]
        return self.probe.snapshot()["pressures"]

    def stop(self) -> dict[str, int]:
        try:
            self.probe.close()
            if self.bus is not None:
                self.bus.close()
        finally:
            codes = self.group.stop()
            self.valve.stop_hub()
        return codes


def _scenario_file(path: Path, body: str) -> str:
    path.write_text("reference_generator:\n  ros__parameters:\n    " + body + "\n")
    return str(path)


def _start_bench(out: Path, situation: str, domain: int, bench: str = "sim",
                 hosts: Hosts | None = None, env_update: dict | None = None) -> Bench:
    from airbrake_ros.ros.fault_probe import FaultProbe  # rclpy only now
    hosts = hosts or Hosts()
    scenario = _scenario_file(out / f"{situation}.yaml", SCENARIOS[situation])
    valve = ValveSide(bench)
    files = experiment_files(scenario, valve)
    file_args = [a for f in files for a in ("--params-file", f)]
    wall = ["-p", "use_sim_time:=false"]
    argv = {"mcap_recorder": file_args + wall + ["-p", f"output_directory:={out / 'bag'}"],
            "pid_controller": file_args + wall,
            "reference_generator": file_args + wall + ["-p", "autostart:=false"]}
    env = join_domain(domain)
    env.update(env_update or {})
    os.environ.update(env_update or {})
    group = ProcessGroup(out / "logs", env)
    if valve.is_can:
        port = valve.start_hub(out / "logs")
        argv["can_bridge"] = file_args + ["-p", f"port:={port}"]
        argv["valve_emulator"] = file_args + ["-p", f"port:={port}"]
    else:
        argv["plant_sim"] = file_args + ["-p", "clock_mode:=realtime"]
    b = Bench(group, argv, None, 0.0, ReferenceProfile.from_parameters(
        load(ScenarioParameters, files, "reference_generator")), out, valve, hosts)
    try:
        for name in argv:
            b.start(name)
        b.probe = FaultProbe()
        if valve.is_can:
            from airbrake_ros.can.bus import CanBusSettings
            from airbrake_ros.can.bus_watch import BusWatch
            b.bus = BusWatch(CanBusSettings(port=valve.hub_port))
        deadline = time.monotonic() + 60.0
        while not (_recorder_matched(b.probe) and b.probe.arm(OWNER)):
            if group.failed() or time.monotonic() > deadline:
                raise BenchError(f"the bench did not come up (logs in {out / 'logs'})")
            time.sleep(0.1)
        if b.probe.call("start") is None:
            raise BenchError("the reference generator's start service did not answer")
    except BaseException:
        if b.probe is not None:
            b.stop()
        else:
            group.stop()
            valve.stop_hub()
        raise
    b.t_start = time.time()
    return b


#: The recorder must have matched these before the scenario starts (as ``airbrake
#: bench`` waits): a sample published before it matched is in no bag and counted nowhere.
#: The probe publishes on the command and reference topics too (the rogue sender, the
#: reference above the envelope), so a match there may be the probe's: the recorder must
#: have received a command (the controller sends its safe command before it is armed)
#: and matched two reference publishers.
RECORDED = {topics.CHAMBER_PRESSURE: ("matched_publishers", 1),
            topics.VALVE_STATE: ("matched_publishers", 1),
            topics.VALVE_COMMAND: ("messages", 1),
            topics.REFERENCE_PRESSURE: ("matched_publishers", 2)}


def _recorder_matched(probe) -> bool:
    """The recorder's latest diagnostics show every publisher of RECORDED matched."""
    latest = {}
    for _t, name, _level, _message, values in probe.snapshot()["diags"]:
        if name.startswith("mcap_recorder:"):
            latest = values
    return all(int(latest.get(f"{key}:/{t.lstrip('/')}", 0) or 0) >= least
               for t, (key, least) in RECORDED.items())


def _gauge_bar(pressure_pa: float) -> float:
    return (pressure_pa - PlantParameters().atmospheric_pressure_pa) / PA_PER_BAR


def _respawn_args(bench: Bench, name: str, last_pa: float | None) -> list[str]:
    """What a supervisor gives a node it starts again: the valve side armed for its owner
    (the bench's decision, as ``arm_at_start`` in a launch file with respawn); the
    simulated chamber at the pressure last measured (the real chamber does not empty when
    its driver restarts: the unpowered solenoids hold the pilot); the reference generator
    holding the reference it had (the experiment goes on)."""
    gauge_pa = max(0.0, (last_pa or 0.0) - PlantParameters().atmospheric_pressure_pa)
    if name in ("plant_sim", "can_bridge"):
        args = ["-p", "arm_at_start:=true", "-p", f"command_owner:={OWNER}"]
        if name == "plant_sim":
            args += ["-p", f"initial_chamber_pressure_gauge_pa:={gauge_pa:.1f}"]
        return args
    if name == "valve_emulator":
        return ["-p", f"initial_chamber_pressure_gauge_pa:={gauge_pa:.1f}"]
    if name == "reference_generator":
        value = bench.profile(time.time() - bench.t_start) / PA_PER_BAR
        path = _scenario_file(bench.out / "respawn.yaml",
                              f"initial_value_gauge_bar: {value}\n    segment_kinds: [hold]"
                              f"\n    segment_values_gauge_bar: [{value}]\n"
                              "    segment_durations_s: [60.0]")
        return ["--params-file", path, "-p", "autostart:=true"]
    return []


def _inject_signal(bench: Bench, kind: str, name: str) -> str:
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
        return ""
    pressures = bench.pressures()
    bench.start(name, _respawn_args(bench, name, pressures[-1][1] if pressures else None))
    return "respawned"


def _inject(bench: Bench, fault: str, partition: Callable[[float], str] | None = None
            ) -> str:
    """Inject ``fault`` for FAULT_S (blocking); a note for the row."""
    probe = bench.probe
    kind, _sep, node = fault.partition("_")
    if kind in ("kill", "stop") and node in NODES:
        return _inject_signal(bench, kind, NODES[node])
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
        return "reset and armed by the operator" if probe.reset_and_arm(OWNER) \
            else "reset or arming refused"
    if fault == "network_partition" and partition is not None:
        return partition(FAULT_S)
    time.sleep(FAULT_S)     # none
    return ""


def _first_report(diags: list, node: str, fragment: str, t_fault: float) -> float | None:
    """Seconds after the fault at which ``node`` first reported it (WARN or worse, the
    message naming it)."""
    for t, name, level, message, *_values in diags:
        if t >= t_fault and name.startswith(node + ":") and level >= 1 \
                and fragment in message:
            return t - t_fault
    return None


def _modes(bench: Bench, snap: dict) -> list[tuple[float, int]]:
    """The valve's applied mode over time: ValveState on DDS; on the CAN bench the
    module's VALVE_STATE and the bridge's commanded mode on the bus, whichever is not
    normal (the module is dead in one row, the bridge in the other)."""
    if bench.bus is None:
        return snap["states"]
    return sorted(snap["bus_module_modes"] + snap["bus_command_modes"])


def _recovered_at(bench: Bench, snap: dict, t_end: float) -> float | None:
    """The first sample after the fault ended within RECOVERED_BAR of the reference with
    the valve in normal mode (all valve modes of the last 20 ms normal)."""
    modes = [(t, m) for t, m in _modes(bench, snap) if t >= t_end]
    for t, p in snap["chamber"]:
        if t < t_end:
            continue
        error = abs(_gauge_bar(p) - bench.profile(t - bench.t_start) / PA_PER_BAR)
        recent = [m for tm, m in modes if t - 0.02 <= tm <= t + 0.001]
        if error < RECOVERED_BAR and recent and all(m == 0 for m in recent):
            return t
    return None


def _snapshot(bench: Bench) -> dict:
    snap = bench.probe.snapshot()
    snap["diags"] = sorted(snap["diags"] + bench.extra_diags(), key=lambda d: d[0])
    if bench.bus is not None:
        snap.update(bench.bus.snapshot())
    snap["chamber"] = bench.pressures() if bench.bus is not None else snap["pressures"]
    return snap


def _watch_after(bench: Bench, t_end: float) -> None:
    """Watch until the loop recovered (and AFTER_RECOVERED_S more), between AFTER_MIN_S
    and AFTER_MAX_S after the fault ended."""
    while True:
        now = time.time()
        if now >= t_end + AFTER_MAX_S:
            return
        if now >= t_end + AFTER_MIN_S:
            rec = _recovered_at(bench, _snapshot(bench), t_end)
            if rec is not None and now >= rec + AFTER_RECOVERED_S:
                return
        time.sleep(0.25)


def _foreign_counts(snap: dict, fault: str) -> tuple[int, int] | None:
    """(rejected by the valve side, seen on the topic by the probe) of the foreign
    sender's commands: the valve side's latest diagnostics values."""
    sender = FOREIGN.get(fault)
    if sender is None:
        return None
    rejected = 0
    for _t, name, _level, _message, values in snap["diags"]:
        if name.startswith(("plant_sim:", "can_bridge:")):
            rejected = max(rejected, int(values.get(f"rejected_sender:{sender}", 0) or 0))
    seen = sum(1 for _t, c in snap["commands"] if c == sender)
    return rejected, seen


def _analyse(bench: Bench, fault: str, t_fault: float, t_end: float, envelope_bar: float,
             baseline: list | None = None) -> dict:
    snap = _snapshot(bench)
    (bench.out / "observed.json").write_text(json.dumps(
        {"t_start": bench.t_start, "t_fault": t_fault, "t_end": t_end,
         **{k: v for k, v in snap.items() if k != "diags"},
         "diags": [d[:4] for d in snap["diags"]]}) + "\n")
    ref = bench.profile
    chamber = [(t, _gauge_bar(p)) for t, p in snap["chamber"]]
    before = [p for t, p in chamber if t < t_fault]
    held = before[-1] if before else float("nan")
    window = [(t, p) for t, p in chamber if t_fault <= t]
    errors = [abs(p - ref(t - bench.t_start) / PA_PER_BAR) for t, p in window]
    during = [abs(p - held) for t, p in window if t <= t_end]
    modes = [(t, m) for t, m in _modes(bench, snap) if t >= t_fault]
    safe = next((t for t, m in modes if m != 0), None)
    # when the valve side applied it, by the stamp of its valve state (published at once
    # on a change, realtime plant_sim): the probe's reception adds the way over DDS
    applied = next((t for t, m in snap.get("state_stamps", []) if t >= t_fault and m != 0),
                   None) if bench.bus is None else None
    if fault in VALVE_SIDE_DEAD:
        safe = applied = None
    hold_start = next((p for t, p in window if safe is not None and t >= safe), None)
    t_watch_end = t_fault if fault != "none" else max(
        [t for t, _m in snap.get("states", [])] or [t_fault])
    from_hold = [abs(p - hold_start) for t, p in window
                 if hold_start is not None and safe <= t <= t_end]
    recovered = _recovered_at(bench, snap, t_end)
    detector, fragment = DETECTED_BY.get(fault, ("", ""))
    detected = _first_report(snap["diags"], detector, fragment, t_fault) if detector \
        else None
    if fault in DETECTOR_ON_BUS and snap.get(DETECTOR_ON_BUS[fault]):
        acted = next((t - t_fault for t, m in snap[DETECTOR_ON_BUS[fault]]
                      if t >= t_fault and m != 0), None)
        if acted is not None and (detected is None or acted < detected):
            detected = acted
    row = {
        "detected_by": (detector if detected is not None else f"{detector}: not detected")
        if detector else ("the bench (the recorder's process ended)"
                          if fault == "kill_recorder" else ""),
        "detection_ms": round(detected * 1e3, 1) if detected is not None else None,
        # the first valve state that is not normal; for a fault that does not interrupt
        # the loop any hold is a late command of the owner on a loaded machine
        "safe_state_ms": round((safe - t_fault) * 1e3, 1) if safe else None,
        "safe_state_applied_ms": round((applied - t_fault) * 1e3, 1) if applied else None,
        "interrupts_loop": fault in INTERRUPTING,
        "held_bar": round(held, 3) if before else None,
        # None: no sample meanwhile (the valve side, the sensor, is dead or frozen)
        "max_off_held_bar": round(max(during), 3) if during else None,
        # from the pressure the valve side's hold began with (what its holding loop keeps)
        "max_off_hold_start_bar": round(max(from_hold), 3) if from_hold else None,
        # false trips: the whole run when there is no fault
        "holds_before_fault": _holds_before(snap, bench.t_start + 0.5, t_watch_end),
        "watched_before_fault_s": round(t_watch_end - bench.t_start - 0.5, 2),
        "max_excursion_bar": round(max(errors), 3) if errors else None,
        "max_pressure_bar": round(max(p for _t, p in window), 3) if window else None,
        "envelope_bar": round(envelope_bar, 3),
        "recovered_s": round(recovered - t_end, 3) if recovered else None,
    }
    also = ALSO_DETECTED_BY.get(fault)
    if also:
        t_also = _first_report(snap["diags"], also[0], also[1], t_fault)
        row["also_detected"] = f"{also[0]} " + (f"{t_also * 1e3:.1f} ms" if t_also
                                                is not None else "not detected")
    if baseline:
        row["max_off_baseline_bar"] = _off_baseline(bench, chamber, t_fault, baseline)
    counts = _foreign_counts(snap, fault)
    if counts is not None:
        row["foreign_rejected"], row["foreign_seen"] = counts
    row["chamber_samples"] = sum(1 for t, _p in snap["pressures"] if t >= bench.t_start)
    return row


def _holds_before(snap: dict, t_from: float, t_fault: float) -> int:
    """How often the valve side went from normal to its safe state in a fault-free stretch
    (a false trip of the command watch: the owner's command later than the watch)."""
    modes = [m for t, m in snap.get("states", []) if t_from <= t < t_fault]
    return sum(1 for a, b in zip(modes, modes[1:]) if a == 0 and b != 0)


def _off_baseline(bench: Bench, chamber: list, t_fault: float,
                  baselines: list[list]) -> float:
    """The largest distance of the chamber, from the fault on, outside the band of the
    fault-free runs (each ``baseline``: scenario s, bar) at the same scenario time: the
    lowest and the highest of them (their samples either side of it). One run is not a
    measure of what the realtime loop does: the same step overshot to 4.05 bar in one
    run and to 4.44-4.57 in others (the PID's commands 20-90 ms late on a loaded
    machine, doc/safety.md section 9.4)."""
    import bisect
    if baselines and isinstance(baselines[0], tuple):
        baselines = [baselines]          # one trace
    indexed = [([t for t, _p in b], b) for b in baselines if b]
    worst = 0.0
    for t, p in chamber:
        if t < t_fault:
            continue
        s = t - bench.t_start
        near = []
        for times, b in indexed:
            i = bisect.bisect_left(times, s)
            if 0 < i < len(times):   # the samples either side: runs differ in phase
                near += (b[i - 1][1], b[i][1])
        if near:
            worst = max(worst, min(near) - p, p - max(near))
    return round(worst, 3)


def goals(row: dict) -> dict:
    """The goals of issue 12 for this row: True (met), False (missed) or None (does not
    apply). ``detected``/``safe_state``: within three control periods, for a fault that
    interrupts the loop; ``held``: a controller-side fault keeps the chamber within
    0.2 bar of what it held (in a step: of the pressure the valve side's hold began
    with; of the fault-free run where the loop goes on: the rogue senders, a refused
    reference); ``envelope``: never above it; ``foreign``: no command of a non-owner
    applied (all the probe saw rejected); ``losses``: the recording complete or its
    losses counted (never fewer samples in the bag than the probe saw with none counted
    as lost); ``recovered``: by itself once the fault ended."""
    fault = row["fault"]
    out = {}
    interrupting = fault in INTERRUPTING
    det = row.get("detection_ms")
    out["detected"] = (det is not None and det <= GOAL_DETECT_MS) if interrupting else None
    if interrupting and fault not in VALVE_SIDE_DEAD:
        s = row.get("safe_state_ms")
        out["safe_state"] = s is not None and s <= GOAL_DETECT_MS
    else:
        out["safe_state"] = None
    if fault in CONTROLLER_SIDE:
        key = "max_off_held_bar" if interrupting or "max_off_baseline_bar" not in row \
            else "max_off_baseline_bar"
        if interrupting and row.get("situation") == "step":
            # in a step nothing is held until the valve side holds: until the fault is
            # detected (within the three periods) the chamber goes on at the step's rate,
            # 15-20 bar/s on a charge, i.e. 0.3-0.5 bar in 20-25 ms; what the hold keeps
            # is the pressure it began with
            key = "max_off_hold_start_bar"
        out["held"] = row.get(key) is not None and row[key] <= GOAL_HELD_BAR
    else:
        out["held"] = None
    if row.get("max_pressure_bar") is not None:
        out["envelope"] = row["max_pressure_bar"] <= row["envelope_bar"]
    if "foreign_rejected" in row:
        # rejected by name, and none applied: every command the probe saw on the topic
        # rejected by the valve side (it counts them by sender); where it counted fewer
        # (lost between participants, or applied), the chamber must stay within the band
        # of the fault-free runs: one applied command of full supply or exhaust would move
        # it by tenths of a bar within its 10 ms
        all_rejected = row["foreign_rejected"] >= row.get("foreign_seen", 0)
        out["foreign"] = row["foreign_rejected"] > 0 and (all_rejected or row.get(
            "max_off_baseline_bar", row.get("max_off_held_bar", 0)) <= GOAL_HELD_BAR)
    out["losses"] = row.get("silent_loss", 0) == 0 if "recording" in row else None
    out["recovered"] = row.get("recovered_s") is not None if fault not in (
        "kill_recorder",) else None
    return out


def missed(row: dict) -> str:
    """The goals a row misses, comma-separated ("" when it meets all that apply)."""
    return ", ".join(k for k, v in row.get("goals", {}).items() if v is False)


def _settled(bench: Bench) -> str | None:
    """Why the bench does not hold 3 bar before the fault, or None: a realtime loop on an
    overloaded machine answers samples too late, the valve side rejects the stale
    commands and holds, and a fault measured then would say nothing.

    The valve side must be in normal mode for NORMAL_BEFORE_FAULT_S before the fault
    (what the row measures, the first safe state after the fault and the pressure held,
    needs the loop running then). An earlier false trip of the command watch that
    recovered is no reason to skip the row: it is counted (``holds_before_fault``). Until
    session 6 any trip in the 0.3 s before the step skipped it: the e-stop's step row
    did not run, for two held valve states 0.1-0.3 s before the fault."""
    hold_end = bench.t_start + SETTLE_S - 0.06     # before the step of "step"
    recent = [(t, _gauge_bar(p)) for t, p in bench.pressures()
              if hold_end - 0.5 < t < hold_end]
    if len(recent) < 25:
        return (f"not run: {len(recent)} samples in 0.5 s before the fault (50 expected): "
                "the machine is overloaded")
    worst = max(abs(p - bench.profile(t - bench.t_start) / PA_PER_BAR) for t, p in recent)
    if worst > RECOVERED_BAR:
        return (f"not run: the loop did not hold the reference before the fault (off by "
                f"{worst:.2f} bar): the machine is overloaded")
    snap = _snapshot(bench)
    now = time.time()
    held = [t for t, m in _modes(bench, snap) if now - NORMAL_BEFORE_FAULT_S < t and m != 0]
    if held:
        return (f"not run: the valve side was in its safe state {len(held)} times in the "
                f"{NORMAL_BEFORE_FAULT_S:.1f} s before the fault (the controller's commands "
                "late by more than the command watch): the machine is overloaded")
    return None


def _bag_losses(bag: Path, row: dict, probe_seen: dict[str, list],
                t_start: float) -> None:
    """The recording: complete, or what it lost (counted by the recorder); and a loss
    nobody counted: messages the probe received, from the scenario's start (the recorder
    had matched every publisher then) to shortly before the bag's last message, that are
    not in the bag while the recorder reported none lost. Messages are matched by who they
    are (a command's sender and sequence, a sample's stamp), not by arrival times: the
    probe's and the recorder's clocks of one message differ by a fraction of a
    millisecond, and a message at the window's edge would otherwise count as lost."""
    from airbrake_ros.bag.reader import BagReadError, bag_summary
    try:
        check_recording(bag)
        row["recording"] = "complete"
    except BenchError as exc:
        text = str(exc)
        row["recording"] = ("not complete: the bag did not close (its recorder was "
                            "killed; airbrake bag recover rebuilds it)"
                            if "did not close" in text else text.split(" (the bag")[0])
    try:
        summary = bag_summary(bag, allow_empty=True)
    except BagReadError:
        return
    from airbrake_ros.bag.sequence_gaps import command_gaps
    lost = int(summary["custom_data"].get("recorder.lost_messages", "0") or 0)
    if not summary["message_count"]:
        return
    gaps = command_gaps(bag)   # a respawned sender's early commands, counted by sequence
    row["commands_missing_by_sequence"] = gaps.missing
    first = max(summary["start_ns"] * 1e-9, t_start)
    last = summary["end_ns"] * 1e-9 - BAG_END_MARGIN_S
    from airbrake_ros.bag.reader import read_messages
    silent = {}
    for topic, seen in probe_seen.items():
        name = "/" + topic.lstrip("/")
        kept = Counter(_identity(name, m[3]) for m in read_messages(bag, [name]))
        # what the probe saw after the last message the recorder got was cut by the
        # bench's stop (every process stopped at once: a recorder behind by 140 ms at
        # the stop "lost" the last 8 samples of a fault-free run), not lost meanwhile
        until = min(last, max((t for t, who in seen if who in kept), default=last))
        expected = Counter(who for t, who in seen if first <= t <= until)
        missing = sum((expected - kept).values())
        counted = lost + (gaps.missing if name.endswith("/" + topics.VALVE_COMMAND) else 0)
        if missing > counted and row["fault"] != "kill_recorder":
            silent[name] = missing - counted
    row["silent_loss"] = sum(silent.values())
    if silent:
        row["silent_loss_by_topic"] = silent


def _identity(topic: str, msg) -> tuple[str, int] | int:
    """Who a recorded message is: as the probe names it (fault_probe.command_ids and
    pressure_ids)."""
    if topic.endswith("/" + topics.VALVE_COMMAND):
        return (msg.controller, int(msg.sequence))
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def run_row(fault: str, situation: str, out: Path, domain: int,
            log: Callable[[str], None] = print, bench: str = "sim",
            baseline: list[list] | None = None) -> dict:
    """One fault on a fresh bench; its row."""
    row = {"fault": fault, "situation": situation, "what": FAULTS[fault], "bench": bench}
    if fault == "network_partition":
        from airbrake_ros.runner import partition
        row.update(partition.run_partition_row(situation, out, domain, log))
        row["goals"] = goals(row) if "recording" in row else {}
        return row
    for attempt in range(1, NOT_RUN_ATTEMPTS + 1):
        result = _run_on_bench(dict(row), out, domain, log, bench, baseline)
        if not result.get("note", "").startswith("not run") or attempt == NOT_RUN_ATTEMPTS:
            break
        # the bench did not settle (a passing load): a fresh one, this one's logs kept
        log(f"faults: {fault} ({situation}): {result['note']}; again on a fresh bench")
        kept = out.with_name(f"{out.name}_not_run_{attempt}")
        shutil.rmtree(kept, ignore_errors=True)
        out.rename(kept)
    if attempt > 1:
        result["attempts"] = attempt
        result["note"] = (result.get("note", "") + f" (attempt {attempt})").strip()
    return result


def _run_on_bench(row: dict, out: Path, domain: int, log, bench_name: str,
                  baseline: list | None, hosts: Hosts | None = None,
                  env_update: dict | None = None,
                  partition: Callable[[float], str] | None = None,
                  extra_diags: Callable[[], list] | None = None) -> dict:
    fault, situation = row["fault"], row["situation"]
    out.mkdir(parents=True, exist_ok=True)
    files = experiment_files("step_4bar", ValveSide(bench_name))  # plant, envelope
    plant = load(PlantParameters, files, "plant_sim")
    envelope = envelope_limit_gauge_pa(load(EnvelopeParameters, files, "plant_sim"),
                                       plant.supply_pressure_gauge_pa) / PA_PER_BAR
    bench = _start_bench(out, situation, domain, bench_name, hosts, env_update)
    if extra_diags is not None:
        bench.extra_diags = extra_diags
    try:
        time.sleep(max(0.0, bench.t_start + SETTLE_S - time.time()))
        settled = _settled(bench)
        if settled is not None:
            row["note"] = settled
            return row
        t_fault = time.time()
        row["note"] = _inject(bench, fault, partition)
        t_end = time.time()
        _watch_after(bench, t_end)
        row.update(_analyse(bench, fault, t_fault, t_end, envelope, baseline))
        snap = bench.probe.snapshot()
        t_start = bench.t_start
        arrivals = {topics.CHAMBER_PRESSURE: snap["pressure_ids"],
                    topics.VALVE_COMMAND: snap["command_ids"]}
    finally:
        codes = bench.stop()
    _bag_losses(out / "bag", row, arrivals, t_start)
    row["exit_codes"] = codes
    row["goals"] = goals(row)
    log(f"faults: {fault} ({situation}, {bench_name}): " + ", ".join(
        f"{k} {row.get(k)}" for k in ("detected_by", "detection_ms", "safe_state_ms",
                                      "max_off_held_bar", "max_excursion_bar",
                                      "recovered_s", "recording"))
        + f"; missed: {missed(row) or 'none'}")
    return row


def baseline_trace(out: Path) -> list | None:
    """(scenario s, chamber bar) of a fault-free row's ``observed.json``."""
    try:
        obs = json.loads((out / "observed.json").read_text())
    except (OSError, ValueError):
        return None
    chamber = obs.get("bus_pressures") or obs["pressures"]
    return [(t - obs["t_start"], _gauge_bar(p)) for t, p in chamber]


COLUMNS = (("fault", "fault"), ("situation", "at"), ("bench", "bench"),
           ("detected_by", "detected by"), ("detection_ms", "after ms"),
           ("safe_state_ms", "safe state ms"), ("safe_state_applied_ms", "applied ms"),
           ("max_off_held_bar", "off held bar"),
           ("max_off_hold_start_bar", "off hold start bar"),
           ("max_excursion_bar", "off ref bar"), ("max_pressure_bar", "max bar"),
           ("recovered_s", "recovered s"), ("recording", "recording"),
           ("missed", "goals missed"), ("note", "note"))


def _cell(row: dict, key: str) -> str:
    if key == "missed":
        return missed(row) if row.get("goals") else ""
    if key == "detected_by" and row.get("also_detected"):
        return f"{row.get(key)}; {row['also_detected']}"
    value = row.get(key)
    return "" if value is None else str(value).replace("|", "/")


def markdown(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(h for _k, h in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r, k) for k, _h in COLUMNS) + " |")
    return "\n".join(lines)


def run_campaign(out: Path, faults=None, situations=("hold", "step"), domain: int = 1,
                 log: Callable[[str], None] = print,
                 dds_transport: str = "udp_loopback", bench: str = "sim",
                 baseline_runs: int = 3) -> list[dict]:
    """Every fault in every situation; writes ``faults.md`` and ``faults.json``.

    ``dds_transport`` of every node and of the probe (``AIRBRAKE_DDS_TRANSPORT``):
    ``udp_loopback`` by default, as the CAN bench: with Fast DDS's shared memory a process
    stopped by SIGSTOP stalled the publishes of the valve side towards it for up to 2 s
    (its port's health check, doc/can.md), so that a frozen controller froze the plant;
    ``rmw_default`` shows that. ``bench``: ``sim`` or ``can`` (its rows by default:
    :data:`BENCH_FAULTS`). The fault-free row (``none``), when it is run first, is run
    ``baseline_runs`` times: the band of those runs is the baseline of
    ``max_off_baseline_bar`` (one run is not: a realtime step overshoots differently from
    run to run).
    """
    os.environ["AIRBRAKE_DDS_TRANSPORT"] = dds_transport
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    baselines: dict[str, list] = {}
    for fault in faults or list(BENCH_FAULTS[bench]):
        for situation in situations:
            runs = max(1, baseline_runs) if fault == "none" else 1
            for run in range(runs):
                name = f"{fault}_{situation}" + (f"_r{run + 1}" if run else "")
                row_dir = out / name if bench == "sim" else out / f"{name}_{bench}"
                row = run_row(fault, situation, row_dir, domain, log, bench,
                              baselines.get(situation))
                if fault == "none":
                    trace = baseline_trace(row_dir)
                    if trace:
                        baselines.setdefault(situation, []).append(trace)
                    row["note"] = ((row.get("note") or "") + f" (fault-free run {run + 1} "
                                   f"of {runs})").strip()
                rows.append(row)
                _write(out, rows)
    return rows


def _write(out: Path, rows: list[dict]) -> None:
    (out / "faults.json").write_text(json.dumps(rows, indent=2) + "\n")
    (out / "faults.md").write_text(markdown(rows) + "\n")


def partition_child_main(argv=None) -> int:
    """The partition row inside the valve host (:mod:`airbrake_ros.runner.partition`):
    the bench over the link, the fault, the row (``row.json``)."""

    from airbrake_ros.runner import partition as net
    parser = argparse.ArgumentParser(prog="airbrake_ros.runner.faults")
    parser.add_argument("--partition-child", action="store_true", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--situation", required=True, choices=tuple(SCENARIOS))
    parser.add_argument("--domain-id", type=int, required=True)
    parser.add_argument("--ctl-profile", required=True)
    args = parser.parse_args(argv)
    out = Path(args.out)
    valve_env = net.host_env(os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"])
    ctl_env = dict(join_domain(args.domain_id), **net.host_env(args.ctl_profile))
    os.environ.update(valve_env)        # join_domain set LOCALHOST for this process
    hosts = Hosts(prefix={n: net.nsenter(net.CTL_NS) for n in net.CTL_NODES},
                  env={n: ctl_env for n in net.CTL_NODES})
    observer = net.observer(out, ctl_env)
    row = {"fault": "network_partition", "situation": args.situation,
           "what": FAULTS["network_partition"], "bench": "sim (two hosts)"}
    try:
        _run_on_bench(row, out, args.domain_id, print, "sim", None, hosts, valve_env,
                      net.link_down, lambda: net.read_diags(out / "ctl_diagnostics.jsonl"))
        note = row.get("note", "")
        if note.startswith("link down"):
            row["link_down_s"] = float(note.split()[2])
    finally:
        if observer.poll() is None:
            os.killpg(observer.pid, signal.SIGINT)
            try:
                observer.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(observer.pid, signal.SIGKILL)
                observer.wait()
        net.ip("link", "set", net.VALVE_IF, "up", check=False)
    (out / "row.json").write_text(json.dumps(row, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(partition_child_main())
