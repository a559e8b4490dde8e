"""Benchmark of the valve behind CAN: round trip and frames per second of ``can_bridge``.

Every component is its own process, as on the bench: the loopback CAN hub
(``python -m airbrake_ros.cli.can_hub``), ``valve_emulator`` and ``can_bridge``;
this script is the controller (an rclpy node) and, for the throughput phases, a CAN
client of the hub.

1. Round trip, one command in flight: a ``ValveCommand`` published on ROS -> bridge ->
   CAN -> emulator (applies it; with ``status_on_command`` it answers at once) -> CAN ->
   bridge -> the ``/brake/chamber_pressure`` message of that answer on ROS (identified by
   the ``/brake/valve_state`` published right after it, which echoes the command's
   sequence). Median, p99 and max.
2. The same with the emulator's normal 10 ms status cycle: command to the first pressure
   message that reflects it (adds the wait for the next sample, 0-10 ms).
3. Transmit throughput: ``ValveCommand`` messages at increasing rates; command frames
   per second the bridge puts on the bus (counted by a CAN client of the hub).
4. Receive throughput: a generator client offers valid status frames at increasing rates
   (the emulator stopped); frames per second the bridge decodes, supervises and publishes
   on ROS (the bridge's diagnostics counters; this script's subscription for ROS).
   A 250 kbit/s J1939 bus carries at most ~2000 such frames per second.

Run: ``.venv/bin/python bench/bench_can_roundtrip.py [--samples 1000]``; results also in
``out/bench_can_roundtrip.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def percentile(values, q):
    v = sorted(values)
    return v[min(len(v) - 1, int(q * len(v)))] if v else float("nan")


def summary(values_s):
    ms = [v * 1e3 for v in values_s]
    return {"n": len(ms), "median_ms": round(statistics.median(ms), 3),
            "p99_ms": round(percentile(ms, 0.99), 3), "max_ms": round(max(ms), 3),
            "min_ms": round(min(ms), 3)}


class Procs:
    def __init__(self, log_dir: Path, env: dict):
        self.log_dir = log_dir
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name, argv):
        log = open(self.log_dir / f"{name}.log", "wb")
        self.procs[name] = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL, env=self.env,
                                            process_group=0)
        log.close()
        return self.procs[name]

    def stop(self, name):
        p = self.procs.pop(name, None)
        if p is None or p.poll() is not None:
            return
        os.killpg(p.pid, signal.SIGINT)
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()

    def stop_all(self):
        for name in list(self.procs):
            self.stop(name)


def generator(port: int, duration_s: float, rate_fps: float, result: dict) -> None:
    """Valid status frames (pressures + state pairs) at ``rate_fps`` (a thread)."""
    from airbrake_ros.can.bus import CanBusSettings, make_message, open_bus
    from airbrake_ros.can.protocol import valve_protocol
    from airbrake_ros.core.can import codec as cc
    proto = valve_protocol()
    bus = open_bus(CanBusSettings(port=port))
    status = cc.ValveStatus(mode=0, command_timeout=False, supply_duty=0.0, exhaust_duty=0.0)
    frames = [(make_message(*proto.encode_pressures(2e5 + 1000 * k, 6.8e5, 0, k)),
               make_message(*proto.encode_state(status, k))) for k in range(16)]
    sent = 0
    burst = 10                          # pairs per burst
    interval = 2 * burst / rate_fps
    t0 = time.perf_counter()
    k = 0
    next_t = t0
    while time.perf_counter() - t0 < duration_s:
        for _ in range(burst):
            a, b = frames[k]
            bus.send(a)
            bus.send(b)
            k = (k + 1) % 16
            sent += 2
        next_t += interval
        delay = next_t - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
    result["sent"] = sent
    result["seconds"] = time.perf_counter() - t0
    bus.shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--cyclic-samples", type=int, default=300)
    parser.add_argument("--flood-s", type=float, default=1.5)
    parser.add_argument("--tx-rates", type=float, nargs="+", default=[500, 1000, 2000, 4000])
    parser.add_argument("--rx-rates", type=float, nargs="+",
                        default=[1000, 2000, 4000, 8000, 16000])
    parser.add_argument("--domain-id", type=int, default=int(os.environ.get(
        "ROS_DOMAIN_ID", "87")))
    parser.add_argument("--out", default=str(ROOT / "out" / "bench_can_roundtrip.json"))
    args = parser.parse_args()

    os.environ.update(ROS_DOMAIN_ID=str(args.domain_id),
                      ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                      RMW_IMPLEMENTATION=os.environ.get("RMW_IMPLEMENTATION",
                                                        "rmw_fastrtps_cpp"))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    log_dir = ROOT / "out" / "bench_can_roundtrip_logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    procs = Procs(log_dir, env)
    port_file = log_dir / "hub.port"
    port_file.unlink(missing_ok=True)
    results: dict = {}
    try:
        procs.start("can_hub", [sys.executable, "-m", "airbrake_ros.cli.can_hub",
                                "--port", "0", "--port-file", str(port_file),
                                "--rt-priority", "20"])
        while not port_file.is_file():
            time.sleep(0.02)
        port = int(port_file.read_text())
        cfg = [str(ROOT / "config" / f) for f in ("plant.yaml", "can_bridge.yaml",
                                                  "valve_emulator.yaml")]
        files = sum((["--params-file", f] for f in cfg), [])

        def start_emulator(on_command: bool):
            procs.start("valve_emulator", [str(BIN / "valve_emulator"), "--ros-args", *files,
                                           "-p", f"port:={port}", "-p",
                                           f"status_on_command:={str(on_command).lower()}"])

        start_emulator(True)
        procs.start("can_bridge", [str(BIN / "can_bridge"), "--ros-args", *files,
                                   "-p", f"port:={port}", "-p", "diagnostics_period_s:=0.2",
                                   "-p", "command_timeout_s:=1.0"])
        results.update(run_ros(args, port, procs, start_emulator))
    finally:
        procs.stop_all()
    results["machine"] = {"cpus": os.cpu_count()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps(results, indent=2))
    return 0


def run_ros(args, port, procs, start_emulator) -> dict:
    import rclpy
    from airbrake_msgs.msg import ValveCommand, ValveState
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import FluidPressure

    from airbrake_ros.can.bus import CanBusSettings, open_bus
    from airbrake_ros.can.protocol import valve_protocol
    from airbrake_ros.interface import topics
    from airbrake_ros.ros.qos import CONTROL_QOS

    rclpy.init(args=[])
    node = rclpy.create_node("bench_can_roundtrip")
    pub = node.create_publisher(ValveCommand, topics.VALVE_COMMAND, CONTROL_QOS)
    state = {"pressure_t": None, "pressures": 0, "echo": {}, "diag": {}, "first_p": {}}
    seq = [0]
    pending = {}

    def on_pressure(_msg):
        now = time.perf_counter()
        state["pressure_t"] = now
        state["pressures"] += 1
        for k, t_pub in list(pending.items()):
            state["first_p"].setdefault(k, now)

    def on_state(msg):
        k = msg.last_command_sequence
        if k in pending and k not in state["echo"]:
            state["echo"][k] = state["pressure_t"]

    def on_diag(msg):
        for s in msg.status:
            if s.name.startswith("can_bridge"):
                state["diag"] = {kv.key: kv.value for kv in s.values}
                state["diag"]["_level"] = s.level

    node.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE, on_pressure,
                             CONTROL_QOS)
    node.create_subscription(ValveState, topics.VALVE_STATE, on_state, CONTROL_QOS)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, 10)

    def spin_until(cond, timeout):
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                return False
            rclpy.spin_once(node, timeout_sec=0.005)
        return True

    def send(u_supply):
        seq[0] += 1
        k = seq[0]
        pending[k] = time.perf_counter()
        pub.publish(ValveCommand(sequence=k, u=u_supply, supply_duty=u_supply,
                                 exhaust_duty=0.0, mode=ValveCommand.MODE_NORMAL,
                                 controller="bench"))
        return k

    out = {}
    try:
        assert spin_until(lambda: pub.get_subscription_count() > 0 and state["pressures"] > 5,
                          30), "bridge not up"
        # keep the link's controller watchdog happy and wait for ok
        for _ in range(20):
            send(0.0)
            spin_until(lambda: False, 0.01)
        spin_until(lambda: state["diag"].get("state") == "ok", 10)

        # 1. round trip with the emulator answering every command at once
        rtt = []
        for i in range(args.samples):
            k = send(0.15 if i % 2 else 0.0)
            t_pub = pending[k]
            ok = spin_until(lambda: k in state["echo"], 1.0)
            if ok:
                rtt.append(state["echo"][k] - t_pub)
            pending.pop(k, None)
            spin_until(lambda: False, 0.002)  # leave the cyclic traffic some room
        out["round_trip_status_on_command"] = summary(rtt)

        # 2. with the normal 10 ms status cycle
        procs.stop("valve_emulator")
        start_emulator(False)
        spin_until(lambda: state["diag"].get("state") == "ok", 10)
        for _ in range(20):
            send(0.0)
            spin_until(lambda: False, 0.01)
        cyc = []
        state["echo"].clear()
        import random
        phase = random.Random(1)
        for i in range(args.cyclic_samples):
            spin_until(lambda: False, phase.uniform(0.0, 0.01))  # any phase to the cycle
            k = send(0.0)
            t_pub = pending[k]
            if spin_until(lambda: k in state["echo"], 1.0):
                cyc.append(state["echo"][k] - t_pub)
            pending.pop(k, None)
        out["round_trip_cyclic_10ms"] = summary(cyc)
        diag = dict(state["diag"])
        out["bridge_command_echo_ms_median"] = diag.get("command_echo_ms_median")

        # 4. transmit throughput (emulator still up: the link stays ok)
        sniff = open_bus(CanBusSettings(port=port))
        proto = valve_protocol()
        counted = {"n": 0}
        stop = threading.Event()

        def count():
            while not stop.is_set():
                m = sniff.recv(0.05)
                if m is not None and m.arbitration_id == proto.ids["VALVE_COMMAND"]:
                    counted["n"] += 1
        th = threading.Thread(target=count, daemon=True)
        th.start()
        time.sleep(0.2)
        out["transmit"] = []
        for rate in args.tx_rates:
            spin_until(lambda: False, 0.3)
            n0 = counted["n"]
            t0 = time.perf_counter()
            published = 0
            while time.perf_counter() - t0 < args.flood_s:
                target = t0 + published / rate
                while time.perf_counter() < target:
                    pass
                send(0.0)
                pending.clear()
                published += 1
                if published % 20 == 0:
                    rclpy.spin_once(node, timeout_sec=0)
            t1 = time.perf_counter()
            spin_until(lambda: False, 0.3)
            frames = counted["n"] - n0
            out["transmit"].append({
                "ros_commands_per_s": round(published / (t1 - t0)),
                "command_frames_per_s": round(frames / (t1 - t0)),
                "forwarded_percent": round(100.0 * frames / max(published, 1), 1)})
        stop.set()
        th.join()
        sniff.shutdown()

        # 3. receive throughput: emulator stopped, a generator offers valid status frames
        procs.stop("valve_emulator")
        spin_until(lambda: False, 0.5)
        out["receive"] = []

        def accepted(diag):
            return int(diag.get("frames_accepted_valve_pressures", 0)) + int(
                diag.get("frames_accepted_valve_state", 0))
        for rate in args.rx_rates:
            spin_until(lambda: False, 0.5)
            before = dict(state["diag"])
            p0 = state["pressures"]
            gen = {}
            th = threading.Thread(target=generator, args=(port, args.flood_s, rate, gen))
            th.start()
            while th.is_alive():
                rclpy.spin_once(node, timeout_sec=0.01)
            spin_until(lambda: False, 1.0)
            after = dict(state["diag"])
            secs = gen["seconds"]
            acc = accepted(after) - accepted(before)
            out["receive"].append({
                "frames_offered_per_s": round(gen["sent"] / secs),
                "frames_accepted_per_s": round(acc / secs),
                "accepted_percent": round(100.0 * acc / max(gen["sent"], 1), 1),
                "pressure_messages_received_per_s": round((state["pressures"] - p0) / secs),
                "rejected": int(after.get("frames_rejected", 0))
                - int(before.get("frames_rejected", 0)),
                "ros_messages_dropped_by_bridge": int(after.get("publish_queue_dropped", 0))
                - int(before.get("publish_queue_dropped", 0))})
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return out


if __name__ == "__main__":
    raise SystemExit(main())
