"""``can_bridge``: the valve behind CAN, seen from ROS exactly as ``plant_sim``.

Subscribes to ``/brake/valve_command`` and sends ``VALVE_COMMAND`` frames to the valve's
CAN I/O module (``config/airbrake_valve.dbc``); publishes the module's pressures on
``/brake/chamber_pressure`` and ``/brake/supply_pressure`` (``sensor_msgs/FluidPressure``,
Pa absolute, stamped with the frame's receive time) and its state on
``/brake/valve_state``, on the same topics, with the same types and QoS as the simulator,
so that estimator, controllers and recorder cannot tell the difference. Realtime only:
the valve keeps its own clock. The bus is watched by a receive thread that never waits on
DDS (a publishing thread takes the messages); commands go out from the executor at once.

The bus is python-can's (``interface``/``channel``: socketcan on a real bench; here the
loopback hub of :mod:`airbrake_ros.can.socketcand_hub`, slcan, remote or virtual).
A status time-out, a run of bad frames, a sensor fault reported by the module or a broken
connection puts the link into a fault (:mod:`airbrake_ros.core.can.link`): the bridge
reports it on ``/diagnostics`` at once, sends the safe state (``safe_state``: hold or
vent) every control period instead of the controller's commands, reconnects with
back-off, and returns to forwarding once valid status frames arrive again. Nothing
received from the bus can make it raise; failed sends are counted, not raised.

The valve side's protection (doc/safety.md) is the bridge's as it is ``plant_sim``'s, with
the same services and topics (:class:`~airbrake_ros.ros.valve_side.ValveSideSafety`):
only the armed owner's fresh commands are forwarded; an emergency stop, the disarmed
state and the pressure envelope (judged on every pressure frame, latched here: the
module's own envelope does not latch) replace them on the bus by the stop, safe, vent or
hold state (the module's holding loop keeps the chamber where the hold began).

A managed node (:mod:`airbrake_ros.ros.managed`, doc/safety.md section 10): configure
opens the bus and starts the engine; while inactive the safe state goes on the bus
(disarmed) and no sample is published; cleanup closes the bus (the module's own command
watchdog then applies its safe state).
"""

from __future__ import annotations

import math
import os
import queue
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass

from airbrake_msgs.msg import ValveCommand as ValveCommandMsg
from airbrake_msgs.msg import ValveState
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header

from airbrake_ros.can.bridge_engine import CanBridgeEngine, EngineCallbacks
from airbrake_ros.can.bus import CanBusSettings
from airbrake_ros.can.protocol import valve_protocol
from airbrake_ros.core.can import codec as cc
from airbrake_ros.core.can import link as can_link
from airbrake_ros.core.can.link import LinkParameters
from airbrake_ros.core.parameters import ParameterError, param
from airbrake_ros.core.safety import (
    ENVELOPE_LATCHED,
    ENVELOPE_VENTING,
    CommandGate,
    CommandGateParameters,
    EnvelopeParameters,
    PressureEnvelope,
)
from airbrake_ros.core.units import PA_PER_BAR, AtmosphereParameters
from airbrake_ros.core.valve_driver import (
    MODE_BY_NAME,
    MODE_HOLD,
    MODE_NAMES,
    MODE_VENT,
    ValveCommand,
    ValveDriverParameters,
)
from airbrake_ros.interface import topics
from airbrake_ros.ros import dds_transport, diagnostics, stamps
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.executor import run
from airbrake_ros.ros.managed import ManagedNode
from airbrake_ros.ros.qos import CONTROL_QOS, PeerWatch
from airbrake_ros.ros.valve_side import (
    INACTIVE,
    ValveSideSafety,
    create_valve_side_publishers,
    gated,
)
from airbrake_ros.system.ros_args import node_parameters, ros_args_tokens

VEHICLE_BRAKE_PRESSURE = "/vehicle/brake_application_pressure"
#: Commands of another sender within this long make the diagnostics WARN (then counted).
FOREIGN_RECENT_S = 1.0


@dataclass(frozen=True)
class BridgeSettings(AtmosphereParameters):
    """``atmospheric_pressure_pa`` turns the gauge pressures of PGN 65274 to absolute."""

    dbc_file: str = param("", "DBC of the protocol; empty: config/airbrake_valve.dbc")
    max_counter_delta: int = param(3, "largest accepted step of a status frame's alive "
                                   "counter (2 lost frames)", low=1, high=14)
    pressure_variance_pa2: float = param(
        208.33, "variance put into the FluidPressure messages: the 50 Pa quantization of "
        "the frames ((50 Pa)^2 / 12)", low=0.0, high=1.0e10)
    publish_vehicle_brakes: bool = param(
        True, f"publish PGN 65274 brake application pressure on {VEHICLE_BRAKE_PRESSURE} "
        "when a vehicle ECU broadcasts it")
    stamp_source: str = param(
        "frame", "header stamp of the published samples: frame (the frame's receive time "
        "stamp from the interface: kernel on socketcan, the hub on socketcand; falls back "
        "to the reception time when it is not wall-clock time) or receive (this node's "
        "clock when it handles the frame)", choices=("frame", "receive"))
    diagnostics_period_s: float = param(1.0, "period of /diagnostics (also published at "
                                        "every change of the link state)", low=0.05,
                                        high=60.0)
    dds_transport: str = param(
        "udp_loopback", "DDS transport of this node (when not given: "
        "AIRBRAKE_DDS_TRANSPORT, else udp_loopback) with Fast DDS and "
        "ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: udp_loopback (UDP on 127.0.0.1 only, no "
        "shared memory: Fast DDS blocks a publish ~333 ms when it opens another process's "
        "shared-memory port, see doc/can.md) or rmw_default (what the rmw chooses: shared "
        "memory and UDP). Read before the node starts, from the command line",
        choices=("udp_loopback", "rmw_default"))


class CanBridgeNode(ManagedNode):
    def __init__(self):
        super().__init__("can_bridge")
        self._settings = self.declare_set(BridgeSettings)
        self._bus_settings = self.declare_set(CanBusSettings)
        self._link_params = self.declare_set(LinkParameters)
        # the safe state and the command timeout are tuned while it runs (post-set)
        self._driver_params = self.declare_set(ValveDriverParameters, dynamic=True,
                                               on_change=self._on_driver_params)
        self._gate_params = self.declare_set(CommandGateParameters)
        self._envelope_params = self.declare_set(EnvelopeParameters)
        ros_params.reject_unknown_overrides(self)
        ros_params.keep_time_source(self, "the valve keeps its own clock: realtime only")
        if self.get_parameter("use_sim_time").value:
            raise ParameterError("use_sim_time", "the valve behind CAN keeps its own clock: "
                                 "run the CAN bench in realtime (false)")

    def configure(self) -> None:
        """The protocol, the topics and the CAN engine from the parameters as they are
        now; the bus is opened and watched from here on (inactive: the safe state goes on
        the bus, no sample is published)."""
        self.settings: BridgeSettings = self._settings.value
        self.bus_settings: CanBusSettings = self._bus_settings.value
        self.link_params: LinkParameters = self._link_params.value
        self.driver_params: ValveDriverParameters = self._driver_params.value
        self.gate = CommandGate(self._gate_params.value)
        self.envelope = PressureEnvelope(self._envelope_params.value)
        try:
            protocol = valve_protocol(self.settings.dbc_file)
        except (OSError, ValueError, KeyError) as exc:
            raise ParameterError("dbc_file", str(exc)) from None

        self._pub_pressure, self._pub_supply, self._pub_state = \
            create_valve_side_publishers(self)
        self._pub_brakes = None
        if self.settings.publish_vehicle_brakes:
            self._pub_brakes = self.create_lifecycle_publisher(
                FluidPressure, VEHICLE_BRAKE_PRESSURE, CONTROL_QOS)
        self.diagnostics = diagnostics.Diagnostics(self)
        self._diag_lock = threading.Lock()
        self.create_subscription(ValveCommandMsg, topics.VALVE_COMMAND, self._on_command,
                                 CONTROL_QOS)
        self._commands = 0
        self._inactive_commands = 0
        self._not_forwarded = 0
        self._frame_stamps = 0
        self._publish_max_s = 0.0
        self._publish_dropped = 0
        self._publish_slow = 0
        self._stalls_logged = 0
        self._last_sample_ns = 0
        self._outbox: queue.Queue = queue.Queue(maxsize=1000)   # 5 s of samples
        self._publisher = threading.Thread(target=self._publisher_loop, name="ros-publish",
                                           daemon=True)
        self._publisher.start()
        # stamp of each published sample -> the alive counter of its VALVE_PRESSURES frame,
        # so that a command names the sample it answers (the module measures the latency)
        self._sample_counters: OrderedDict[int, int] = OrderedDict()
        self._samples_lock = threading.Lock()

        self.engine = CanBridgeEngine(
            self.bus_settings, self.link_params, protocol,
            safe_state=self.driver_params.safe_state,
            command_timeout_s=self.driver_params.command_timeout_s,
            max_counter_delta=self.settings.max_counter_delta,
            callbacks=EngineCallbacks(on_pressures=self._on_pressures,
                                      on_state=self._on_state, on_brakes=self._on_brakes,
                                      on_transition=self._on_transition))
        self.create_timer(self.settings.diagnostics_period_s, self._publish_diagnostics,
                          clock=stamps.steady_clock())
        self._chamber_pa = math.nan
        self._safety_lock = threading.Lock()
        self.safety = ValveSideSafety(
            self, self.gate, on_change=self._on_safety_change,
            measured_pressure_pa=lambda: self._chamber_pa,
            reset_faults=self.envelope.reset,
            blocking_fault=lambda: (self.envelope.describe() if self.envelope.blocking
                                    else None))
        self._commands_fault: str | None = None   # DDS: the controllers silent or dead
        self._last_foreign_s = -1.0e9               # monotonic time of a foreign command
        self._recent_foreign: set[str] = set()
        self.command_watch = PeerWatch(self, topics.VALVE_COMMAND, ValveCommandMsg,
                                       on_change=self._on_command_watch)
        self._apply_override()
        b = self.bus_settings
        where = f" at {b.host}:{b.port}" if b.interface in ("socketcand", "remote") else ""
        self.get_logger().info(
            f"can_bridge ready: {b.interface} {b.channel}{where}, status timeout "
            f"{self.link_params.status_timeout_s * 1e3:.0f} ms, safe state "
            f"{self.driver_params.safe_state}, {self.gate.describe()}; "
            f"{dds_transport.last_note or 'DDS transport: rmw default'}")
        self.engine.start()

    def activate(self) -> None:
        """Commands forwarded again (once armed: arm_at_start, or the arm service)."""
        if self.gate.params.arm_at_start:
            self.gate.arm()
        self.safety.notify("activated")

    def deactivate(self) -> None:
        """The safe state on the bus at once, as disarming does."""
        self.gate.disarm()
        self.safety.notify("deactivated")

    def cleanup(self) -> None:
        """The bus closed (the module's own command watchdog applies its safe state)."""
        self._stop(report=False)

    def close(self) -> None:
        if self.configured:
            self._stop(report=True)

    def _stop(self, report: bool) -> None:
        engine = getattr(self, "engine", None)
        if engine is not None:
            engine.stop()
        publisher = getattr(self, "_publisher", None)
        if publisher is None:
            return
        try:
            self._outbox.put_nowait(None)
        except queue.Full:
            pass
        publisher.join(timeout=2.0)
        self._publisher = None
        if not report or engine is None:
            return
        e = engine
        print(f"[can_bridge] stopped: receive loop longest gap {e.rx_gap_max_s * 1e3:.1f} ms "
              f"({e.rx_stalls} over {e.RX_STALL_S * 1e3:.0f} ms), longest publish "
              f"{self._publish_max_s * 1e3:.1f} ms ({self._publish_slow} over 10 ms), "
              f"{self._commands} controller commands", flush=True)

    # --- ROS -> CAN ---------------------------------------------------------------
    def _on_driver_params(self, params: ValveDriverParameters) -> None:
        # plain attribute stores: the CAN receive thread reads them at its next period
        self.driver_params = params
        self.engine.safe_mode = params.safe_mode
        self.engine.link.command_timeout_s = params.command_timeout_s
        self.get_logger().info(f"valve driver: safe state {params.safe_state}, command "
                               f"timeout {params.command_timeout_s} s")

    def _on_command(self, msg: ValveCommandMsg) -> None:
        if not self.active:
            self._inactive_commands += 1   # inactive: the safe state is on the bus
            return
        self._commands += 1
        if self._commands_fault is not None:   # a command again: the controller is back
            self._commands_fault = None
            self._apply_override()
        judged = gated(msg)
        reason = self.gate.check(judged)
        if reason is not None:
            if msg.controller != self.gate.owner:
                if time.monotonic() - self._last_foreign_s >= FOREIGN_RECENT_S:
                    self._recent_foreign = set()
                self._last_foreign_s = time.monotonic()
                self._recent_foreign.add(msg.controller or "(unnamed)")
            self._not_forwarded += 1
            self.get_logger().warning(
                f"valve command #{msg.sequence} of '{msg.controller}' not sent: {reason}",
                throttle_duration_sec=1.0)
            return
        cmd = ValveCommand(u=msg.u, supply_duty=msg.supply_duty,
                           exhaust_duty=msg.exhaust_duty, mode=msg.mode,
                           sequence=msg.sequence, controller=msg.controller,
                           stamp_ns=judged.stamp_ns)
        with self._samples_lock:
            sample = self._sample_counters.get(judged.stamp_ns)
        why = self.engine.submit_command(cmd, sample)
        if why is None:
            self.gate.applied(judged)
            return
        self._not_forwarded += 1
        if why.startswith("rejected"):
            self.get_logger().warning(
                f"valve command #{msg.sequence} not sent, {why} (u={msg.u}, supply="
                f"{msg.supply_duty}, exhaust={msg.exhaust_duty}, mode={msg.mode})",
                throttle_duration_sec=1.0)

    # --- the valve side's protection --------------------------------------------------
    def _override(self) -> tuple[int, str] | None:
        """What goes on the bus instead of the controller's commands, or None."""
        forced = self.safety.forced_state(self.driver_params.safe_state)
        if self.gate.emergency_stop is not None:
            return MODE_BY_NAME[forced[0]], forced[1]
        if self.envelope.state == ENVELOPE_VENTING:
            return MODE_VENT, self.envelope.describe()
        if self.envelope.state == ENVELOPE_LATCHED:
            return MODE_HOLD, self.envelope.describe()
        if forced is not None:
            return MODE_BY_NAME[forced[0]], forced[1]
        if self._commands_fault is not None:
            return self.driver_params.safe_mode, self._commands_fault
        return None

    def _on_command_watch(self, event: str) -> None:
        """DDS says the controllers went silent or one died: the safe state on the bus at
        once, not after command_timeout_s; a restarted controller counts from 1 again."""
        if event == "lost":
            self.gate.forget_sequences()
        fault = self.command_watch.fault
        if fault is not None and self.gate.armed and self.gate.owner:
            self._commands_fault = fault
            self.get_logger().error(f"controller: {fault}: safe state "
                                    f"{self.driver_params.safe_state}",
                                    throttle_duration_sec=1.0)
            self._apply_override()
            self._publish_diagnostics()

    def _apply_override(self) -> None:
        with self._safety_lock:    # the executor (services) and the receive thread (envelope)
            self.engine.set_override(*(self._override() or (None,)))

    def _on_safety_change(self, _event: str) -> None:
        self._apply_override()
        self._publish_diagnostics()

    # --- CAN -> ROS (receive thread) -------------------------------------------------
    def _stamp(self, frame_time_s: float | None = None, sample: bool = False) -> int:
        """Nanoseconds of the header stamp of a frame received now (see stamp_source).

        Sample stamps strictly increase: a controller takes a repeated stamp for a sample
        published again, and frames that waited together (a stalled machine) can carry
        one receive time stamp.
        """
        now_ns = self.get_clock().now().nanoseconds
        stamp = now_ns
        if frame_time_s is not None and self.settings.stamp_source == "frame":
            frame_ns = int(frame_time_s * 1e9)
            # a wall-clock stamp from the interface, not in the future, at most 1 s old
            if now_ns - 1_000_000_000 <= frame_ns <= now_ns + 1_000_000:
                self._frame_stamps += 1
                stamp = min(frame_ns, now_ns)
        if sample:
            stamp = max(stamp, self._last_sample_ns + 1000)
            self._last_sample_ns = stamp
        return stamp

    def _guarded(fn):  # noqa: N805 - a decorator for the callbacks below
        """Run a receive-thread callback unless the context is shut down (SIGINT races the
        receive thread: a publish on a dead context is not an error then)."""
        def wrapper(self, *args):
            if not self.context.ok():
                return
            try:
                fn(self, *args)
            except Exception:
                if self.context.ok():
                    raise
        wrapper.__name__ = fn.__name__
        wrapper.__doc__ = fn.__doc__
        return wrapper

    def _publish(self, publisher, msg) -> None:
        """Hand a message to the publishing thread (the receive thread never waits on
        DDS: a reliable writer can block for hundreds of ms when a reader does not
        acknowledge, measured here, and the bus must be watched meanwhile)."""
        try:
            self._outbox.put_nowait((publisher, msg))
        except queue.Full:
            self._publish_dropped += 1

    def _publisher_loop(self) -> None:
        while True:
            item = self._outbox.get()
            if item is None:
                return
            if callable(item):       # e.g. diagnostics at a change of the link state
                if self.context.ok():
                    item()
                continue
            publisher, msg = item
            t0 = time.perf_counter()
            try:
                publisher.publish(msg)
            except Exception:  # noqa: BLE001 - a dead context during shutdown
                if not self.context.ok():
                    return
                raise
            dt = time.perf_counter() - t0
            if dt > self._publish_max_s:
                self._publish_max_s = dt
            if dt > 0.01:
                self._publish_slow += 1
                if dt > 0.05 and self.context.ok():
                    self.get_logger().warning(
                        f"publishing on {publisher.topic_name} took {dt * 1e3:.0f} ms",
                        throttle_duration_sec=1.0)

    @_guarded
    def _on_pressures(self, ps: cc.PressureStatus, _t: float, frame_t: float) -> None:
        stamp_ns = self._stamp(frame_t, sample=True)
        self.gate.observe_sample(stamp_ns)
        self._judge_envelope(ps)
        with self._samples_lock:
            self._sample_counters[stamp_ns] = ps.counter
            while len(self._sample_counters) > 64:
                self._sample_counters.popitem(last=False)
        stamp = stamps.to_time_msg(stamp_ns)
        self._publish(self._pub_pressure, FluidPressure(
            header=Header(stamp=stamp, frame_id="brake_chamber"),
            fluid_pressure=ps.chamber_pressure_pa,
            variance=self.settings.pressure_variance_pa2))
        self._publish(self._pub_supply, FluidPressure(
            header=Header(stamp=stamp, frame_id="supply"),
            fluid_pressure=ps.supply_pressure_pa,
            variance=self.settings.pressure_variance_pa2))

    def _judge_envelope(self, ps: cc.PressureStatus) -> None:
        """The envelope on every pressure frame: a change of its state changes what the
        bus gets at once (from this receive thread) and is reported at once."""
        atm = self.settings.atmospheric_pressure_pa
        self._chamber_pa = ps.chamber_pressure_pa
        before = self.envelope.state
        if self.envelope.update(ps.chamber_pressure_pa - atm,
                                ps.supply_pressure_pa - atm) != before:
            self._apply_override()
            try:
                self._outbox.put_nowait(self._publish_diagnostics)
            except queue.Full:
                self._publish_dropped += 1

    @_guarded
    def _on_state(self, st: cc.ValveStatus, _t: float, frame_t: float) -> None:
        nan = math.nan
        e = self.engine
        self._publish(self._pub_state, ValveState(
            header=Header(stamp=stamps.to_time_msg(self._stamp(frame_t)), frame_id="valve"),
            supply_opening=st.supply_duty, exhaust_opening=st.exhaust_duty,
            pilot_pressure_pa=nan, spool_position_m=nan, chamber_volume_m3=nan,
            chamber_temperature_k=nan, pushrod_stroke_m=nan, mode=st.mode,
            last_command_sequence=max(0, int(e.last_echo_sequence)),
            rejected_commands=min(2**32 - 1, e.module_rejected_total
                                  + sum(e.command_rejected.values()))))

    @_guarded
    def _on_brakes(self, b: cc.VehicleBrakes, _t: float, frame_t: float) -> None:
        if self._pub_brakes is None or b.application_pressure_pa is None:
            return
        self._publish(self._pub_brakes, FluidPressure(
            header=Header(stamp=stamps.to_time_msg(self._stamp(frame_t)),
                          frame_id=f"j1939_sa_{b.source_address:02x}"),
            fluid_pressure=b.application_pressure_pa + self.settings.atmospheric_pressure_pa,
            variance=0.0))

    @_guarded
    def _on_transition(self, tr: can_link.Transition) -> None:
        def report():  # in the publishing thread: logging goes to /rosout too
            text = f"link {tr.old_state} -> {tr.new_state}: {tr.detail}"
            if tr.new_state in (can_link.FAULT, can_link.DISCONNECTED):
                self.get_logger().error(f"{text}; safe state {self.driver_params.safe_state}",
                                        throttle_duration_sec=0.5)
            else:
                self.get_logger().info(text)
            self._publish_diagnostics()
        try:
            self._outbox.put_nowait(report)
        except queue.Full:
            self._publish_dropped += 1

    # --- diagnostics ----------------------------------------------------------------
    def _link_status(self, snap: dict) -> tuple[int, str]:
        state = snap["state"]
        safe = self.driver_params.safe_state
        if state == can_link.OK:
            if not self.engine.link.controller_timed_out(self.engine.clock()):
                return diagnostics.OK, "status frames valid, commands forwarded"
            message = ("no controller command yet" if self._commands == 0 else
                       f"no controller command for {self.driver_params.command_timeout_s} s")
            return diagnostics.WARN, message + f": safe state {safe} commanded"
        if state == can_link.WAITING:
            return diagnostics.WARN, f"{snap['detail']}; safe state {safe} commanded"
        return (diagnostics.ERROR,
                f"{snap['fault']}: {snap['detail']}; safe state {safe} commanded")

    def _safety_status(self) -> tuple[int, str]:
        """The valve side's protection: what overrides the controller, and foreign senders."""
        g = self.gate
        override = self.engine.override
        if override is not None:
            level = diagnostics.WARN if override[1] in ("disarmed", INACTIVE) \
                else diagnostics.ERROR
            return level, f"{override[1]}: {MODE_NAMES[override[0]]} commanded"
        if not g.owner:
            return diagnostics.WARN, "no command owner: nothing forwarded"
        if time.monotonic() - self._last_foreign_s < FOREIGN_RECENT_S:
            names = ", ".join(sorted(self._recent_foreign))
            return diagnostics.WARN, f"commands of {names} rejected: the owner is {g.owner}"
        return diagnostics.OK, ""

    def _safety_values(self) -> dict:
        g, env = self.gate, self.envelope
        values = {"armed": g.armed, "owner": g.owner,
                  "emergency_stop": g.describe() if g.emergency_stop else "",
                  "envelope": env.state,
                  "envelope_limit_gauge_bar": f"{env.limit_gauge_pa / PA_PER_BAR:.3f}",
                  "over_pressure_trips": env.trips}
        values.update({f"rejected_{k}": v for k, v in g.rejected.items()})
        values.update({f"rejected_sender:{k}": v for k, v in g.foreign_senders.items()})
        return values

    def _publish_diagnostics(self) -> None:
        stall = self.engine.rx_last_stall
        if stall is not None and self.engine.rx_stalls != self._stalls_logged:
            self._stalls_logged = self.engine.rx_stalls
            self.get_logger().warning(
                f"the CAN receive loop stood still {stall[0] * 1e3:.0f} ms at "
                f"{stall[1]:.3f} (this process got no CPU, or a call held the GIL)")
        snap = self.engine.snapshot()
        level, message = self._link_status(snap)
        safety_level, safety_message = self._safety_status()
        if safety_level > level:   # the link's own message stays when it is as bad
            level, message = safety_level, f"{safety_message} (link {snap['state']})"
        values = dict(snap)
        values["faults"] = ",".join(f"{k}={v}" for k, v in sorted(snap["faults"].items()))
        values["samples_stamped_by_frame"] = self._frame_stamps
        values["publish_max_ms"] = round(self._publish_max_s * 1e3, 3)
        values["publishes_over_10ms"] = self._publish_slow
        values["publish_queue_dropped"] = self._publish_dropped
        values["controller_commands"] = self._commands
        values["controller_commands_not_forwarded"] = self._not_forwarded
        values["ignored_while_inactive"] = self._inactive_commands
        values["lifecycle"] = "active" if self.active else "inactive"
        values["safe_state"] = self.driver_params.safe_state
        values.update(self._safety_values())
        values.update(self.command_watch.values())
        if "module_mode" in values:
            values["module_mode"] = MODE_NAMES.get(values["module_mode"], "?")
        with self._diag_lock:
            try:
                self.diagnostics.publish([("can link", level, message, values)])
            except Exception:  # noqa: BLE001 - a dead context during shutdown
                if self.context.ok():
                    raise


# --- the DDS transport (chosen before rclpy.init: the participant is made there) ---------

def requested_dds_transport(argv: list[str], environ=os.environ) -> str:
    """``dds_transport`` as the command line's parameter files and ``-p`` give it (else
    ``AIRBRAKE_DDS_TRANSPORT``, else udp_loopback). A malformed command line gives the
    default here: the node reports it properly."""
    default = environ.get(dds_transport.ENV, "") or BridgeSettings.dds_transport
    try:
        _files, values = node_parameters(ros_args_tokens(argv), "can_bridge")
    except Exception:  # noqa: BLE001 - ParameterError, OSError, YAML: the node reports it
        return default
    value = values.get("dds_transport", default)
    return value if value in dds_transport.CHOICES else default


def configure_dds_transport(argv: list[str], environ=os.environ) -> str:
    """The bridge's DDS transport (:mod:`airbrake_ros.ros.dds_transport`), from its
    ``dds_transport`` parameter; what was done, one line. The bridge is where the
    shared-memory stall hurt most: it froze the CAN receive thread (doc/can.md)."""
    choice = requested_dds_transport(argv, environ)
    environ[dds_transport.ENV] = choice      # and executor.run does the same, not more
    return dds_transport.configure(choice, environ)


def main(args=None) -> int:
    configure_dds_transport(list(sys.argv if args is None else args))
    return run(CanBridgeNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
