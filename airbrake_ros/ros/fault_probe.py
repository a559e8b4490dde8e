"""The fault campaign's hands and eyes on the bench (``airbrake faults``, doc/safety.md).

:class:`FaultProbe` is a node of its own context, spun in a thread of its own: it records
what the bench shows (every chamber pressure sample, reference, valve state, command and
diagnostic status, each with the wall time it arrived), acts as the operator (arming, the
owner, the reference generator's start, the emergency stop and its reset, through the
bench's services) and as the faults that are messages rather than signals: a second
controller, a flood of commands, a reference above the envelope. Everything it records is
plain data for :mod:`airbrake_ros.runner.faults`.
"""

from __future__ import annotations

import math
import threading
import time

import rclpy
from airbrake_msgs.msg import ValveCommand, ValveState
from airbrake_msgs.srv import SwitchValveOwner
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header
from std_srvs.srv import SetBool, Trigger

from airbrake_ros.interface import topics
from airbrake_ros.ros import dds_transport, stamps
from airbrake_ros.ros.diagnostics import level_value
from airbrake_ros.ros.qos import CONTROL_QOS, DIAGNOSTICS_QOS

REFERENCE_START = "/reference_generator/start"


class FaultProbe:
    def __init__(self, name: str = "airbrake_faults"):
        dds_transport.configure()     # the bench's transport (AIRBRAKE_DDS_TRANSPORT)
        self._context = Context()
        rclpy.init(args=[], context=self._context)
        self.node = rclpy.create_node(name, context=self._context)
        self.lock = threading.Lock()
        self.pressures: list[tuple[float, float]] = []      # (wall s, Pa abs)
        self.references: list[tuple[float, float]] = []     # (wall s, Pa abs)
        self.states: list[tuple[float, int]] = []           # (wall s, applied mode)
        # (stamp s, applied mode): when the valve side applied it, by its own clock
        self.state_stamps: list[tuple[float, int]] = []
        self.commands: list[tuple[float, str]] = []         # (wall s, controller)
        # who is who, to find each message in the bag whatever the clocks say:
        # (wall s, (controller, sequence)) and (wall s, the sample's stamp ns)
        self.command_ids: list[tuple[float, tuple[str, int]]] = []
        self.pressure_ids: list[tuple[float, int]] = []
        self.diags: list[tuple[float, str, int, str, dict]] = []
        n = self.node
        n.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE, self._on_pressure,
                              CONTROL_QOS)
        n.create_subscription(FluidPressure, topics.REFERENCE_PRESSURE,
                              lambda m: self._add(self.references, m.fluid_pressure),
                              CONTROL_QOS)
        n.create_subscription(ValveState, topics.VALVE_STATE, self._on_state, CONTROL_QOS)
        n.create_subscription(ValveCommand, topics.VALVE_COMMAND, self._on_command,
                              CONTROL_QOS)
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag,
                              DIAGNOSTICS_QOS)
        # the commands of "another controller" promise nothing (the valve side does not
        # watch them: it says so, and is not told again here)
        self._commands = n.create_publisher(
            ValveCommand, topics.VALVE_COMMAND, CONTROL_QOS,
            event_callbacks=PublisherEventCallbacks(incompatible_qos=lambda info: None))
        self._reference = n.create_publisher(FluidPressure, topics.REFERENCE_PRESSURE,
                                             CONTROL_QOS)
        self._clients = {"arm": n.create_client(SetBool, topics.VALVE_ARM),
                         "switch": n.create_client(SwitchValveOwner,
                                                   topics.VALVE_SWITCH_OWNER),
                         "stop": n.create_client(Trigger, topics.VALVE_EMERGENCY_STOP),
                         "reset": n.create_client(Trigger, topics.VALVE_RESET),
                         "start": n.create_client(Trigger, REFERENCE_START)}
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(n)
        self._thread = threading.Thread(target=self._spin, name="fault-probe", daemon=True)
        self._thread.start()

    # --- recording ---------------------------------------------------------------------
    def _add(self, where: list, value) -> None:
        with self.lock:
            where.append((time.time(), value))

    def _on_pressure(self, msg: FluidPressure) -> None:
        now, stamp = time.time(), msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.lock:
            self.pressures.append((now, msg.fluid_pressure))
            self.pressure_ids.append((now, stamp))

    def _on_command(self, msg: ValveCommand) -> None:
        now = time.time()
        with self.lock:
            self.commands.append((now, msg.controller))
            self.command_ids.append((now, (msg.controller, int(msg.sequence))))

    def _on_state(self, msg: ValveState) -> None:
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        with self.lock:
            self.states.append((time.time(), int(msg.mode)))
            self.state_stamps.append((stamp, int(msg.mode)))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        now = time.time()
        with self.lock:
            for s in msg.status:
                self.diags.append((now, s.name, level_value(s.level), s.message,
                                   {kv.key: kv.value for kv in s.values}))

    def _spin(self) -> None:
        while self._context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.02)
            except Exception:  # noqa: BLE001 - a shutdown race
                return

    def snapshot(self) -> dict:
        """Copies of everything recorded so far."""
        with self.lock:
            return {"pressures": list(self.pressures), "references": list(self.references),
                    "states": list(self.states), "commands": list(self.commands),
                    "command_ids": list(self.command_ids),
                    "pressure_ids": list(self.pressure_ids),
                    "state_stamps": list(self.state_stamps),
                    "diags": list(self.diags)}

    # --- the operator ------------------------------------------------------------------
    def call(self, name: str, request=None, timeout_s: float = 10.0):
        """Call one of the bench's services; its response, or None on a time-out."""
        client = self._clients[name]
        deadline = time.monotonic() + timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                return None
            time.sleep(0.02)
        future = client.call_async(request or client.srv_type.Request())
        while not future.done():
            if time.monotonic() > deadline:
                return None
            time.sleep(0.005)
        return future.result()

    def arm(self, owner: str) -> bool:
        switched = self.call("switch", SwitchValveOwner.Request(
            activate_controller=owner, strictness=SwitchValveOwner.Request.BEST_EFFORT))
        armed = self.call("arm", SetBool.Request(data=True))
        return bool(switched and switched.ok and armed and armed.success)

    def reset_and_arm(self, owner: str) -> bool:
        reset = self.call("reset")
        return bool(reset and reset.success) and self.arm(owner)

    # --- message faults ------------------------------------------------------------------
    def send_commands(self, seconds: float, *, rate_hz: float, u: float = 1.0,
                      mode: int = ValveCommand.MODE_NORMAL, controller: str = "rogue",
                      nan_rate_hz: float = 0.0) -> int:
        """Publish commands as another controller would (fresh stamps, its own sequence);
        ``nan_rate_hz`` more with NaN values. Blocks for ``seconds``; how many it sent."""
        supply, exhaust = (max(u, 0.0), max(-u, 0.0)) if mode == ValveCommand.MODE_NORMAL \
            else (0.0, 0.0)
        total_rate = rate_hz + nan_rate_hz
        sent, sequence = 0, 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            due = int((time.monotonic() - t0) * total_rate) + 1
            # the fault lasts ``seconds`` whatever rate the machine achieves (the note
            # gives it): a publisher that falls behind does not catch up afterwards
            while sent < due and time.monotonic() - t0 < seconds:
                sequence += 1
                bad = nan_rate_hz > 0 and (sent % round(total_rate / nan_rate_hz)) == 0
                value = math.nan if bad else u
                self._commands.publish(ValveCommand(
                    header=Header(stamp=self.node.get_clock().now().to_msg()),
                    sequence=sequence, u=value, supply_duty=math.nan if bad else supply,
                    exhaust_duty=exhaust, mode=mode, controller=controller))
                sent += 1
            time.sleep(0.0005)
        return sent

    def send_reference(self, seconds: float, gauge_pa: float, atmosphere_pa: float,
                       rate_hz: float = 100.0) -> None:
        """Publish a reference (next to the reference generator's) for ``seconds``."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            self._reference.publish(FluidPressure(
                header=Header(stamp=stamps.to_time_msg(self.node.get_clock().now()
                                                       .nanoseconds)),
                fluid_pressure=atmosphere_pa + gauge_pa))
            time.sleep(1.0 / rate_hz)

    def close(self) -> None:
        self._context.try_shutdown()
        self._thread.join(timeout=2.0)


def record_diagnostics(path: str, name: str = "airbrake_faults_observer") -> int:
    """Record every diagnostic status seen (wall time, name, level, message; JSON lines,
    flushed at once) until SIGINT or SIGTERM: the eye of the fault campaign on a host whose
    diagnostics the probe cannot see (the partition's controller host)."""
    import json
    import signal
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_a: stop.set())
    probe = FaultProbe(name)
    written = 0
    try:
        with open(path, "w", encoding="utf-8") as f:
            while not stop.wait(0.05):
                diags = probe.snapshot()["diags"]
                for t, status, level, message, _values in diags[written:]:
                    f.write(json.dumps([t, status, level, message]) + "\n")
                written = len(diags)
                f.flush()
    finally:
        probe.close()
    return 0


def main(argv=None) -> int:
    import argparse
    parser = argparse.ArgumentParser(prog="python -m airbrake_ros.ros.fault_probe")
    parser.add_argument("--diagnostics-log", required=True,
                        help="file of the diagnostics seen (JSON lines)")
    return record_diagnostics(parser.parse_args(argv).diagnostics_log)


if __name__ == "__main__":
    raise SystemExit(main())
