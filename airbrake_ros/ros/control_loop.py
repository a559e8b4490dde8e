"""The ROS side shared by every controller node: inputs, timing, command, status.

A controller node subclasses :class:`ControlLoopNode` and implements ``control(t_s,
reference_gauge_pa, measured_gauge_pa)``, a call into the core. This class

* subscribes to the chamber pressure and the reference; each pressure sample triggers one
  control step, so the command answers a definite sample (its ``header.stamp``);
* with ``synchronize_reference`` (the default under ``use_sim_time``) waits for the
  reference sample of the same stamp and answers with that one (the reference generator
  publishes the next period's ahead), which makes a lockstep run deterministic;
* answers a re-published sample (same stamp) with the command already computed for it, so
  that a lost command never makes the controller integrate the same sample twice; a
  controller triggered by another message (``gs_mpc``, by the estimate) also watches the
  samples in lockstep and repeats its last command when the simulator publishes a sample
  again: the loop stalled after it, and its command may be what was lost (the estimator
  waits for it before it estimates the next sample);
* applies the PWM rule of section 2.2 and publishes ``ValveCommand`` and
  ``ControllerStatus`` (compute time, status) for every step;
* sends the safe command (u = 0: both solenoids closed) while the reference is missing or
  stale, and reports it in diagnostics;
* refuses a reference above the pressure envelope (the valve side's
  :class:`~airbrake_ros.core.safety.EnvelopeParameters`, declared here with the same names
  and defaults, against the measured supply): it keeps the last reference it accepted (or
  sends the safe command when there is none), warns and reports it (doc/safety.md);
* follows the valve side's latched ``/brake/valve_owner``: while the valve side is
  disarmed (or stopped) or another controller owns it, nothing this controller sends is
  applied, so it sends the safe command and keeps its law reset (no integral wound up
  against a valve that did not move); when it becomes the command owner after another
  one, :meth:`ControlLoopNode.on_handover` gets the measured pressure and the last
  applied command to start from.

The controllers are managed nodes (:mod:`airbrake_ros.ros.managed`): configure builds the
loop's topics and the law (:meth:`ControlLoopNode.configure_law`); an inactive controller
sends nothing (its command and status are lifecycle publishers) and restarts its law
afresh when activated.

A controller that acts on another sample than the pressure (``gs_mpc`` on the state
estimate) sets ``trigger_topic``/``trigger_type`` and overrides
:meth:`ControlLoopNode.measured_pressure_pa`; the message is ``self.trigger_msg`` during
``control``. A controller that holds a fixed operating point (the identification exciter) sets
``uses_reference_topic = False`` and returns the point from
:meth:`ControlLoopNode.fixed_reference_gauge_pa`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from airbrake_msgs.msg import ControllerStatus, ValveCommand, ValveOwner
from sensor_msgs.msg import FluidPressure

from airbrake_ros.core.parameters import ParameterSet, param
from airbrake_ros.core.pwm import duties_from_u
from airbrake_ros.core.safety import EnvelopeParameters, envelope_limit_gauge_pa
from airbrake_ros.core.units import PA_PER_BAR, AtmosphereParameters
from airbrake_ros.interface import topics
from airbrake_ros.ros import diagnostics, stamps
from airbrake_ros.ros.managed import ManagedNode
from airbrake_ros.ros.qos import (
    CONTROL_QOS,
    LATCHED_QOS,
    PROMISED_QOS,
    SILENCE_S,
    PeerWatch,
)


@dataclass(frozen=True)
class ControlLoopSettings(AtmosphereParameters):
    """The loop's settings; ``atmospheric_pressure_pa`` turns the topics' absolute
    pressures into the gauge pressures of the control law."""

    pwm_deadband: float = param(0.1, "PWM rule of section 2.2: |u| below it closes both "
                                "solenoids", low=0.0, high=0.9)
    synchronize_reference: str = param(
        "auto", "wait for the reference with the sample's stamp: auto (= use_sim_time), "
        "always or never", choices=("auto", "always", "never"))
    reference_timeout_s: float = param(
        0.5, "a reference older than this (stamp time) is stale: safe command", low=0.0,
        low_open=True, high=60.0)
    diagnostics_period_s: float = param(1.0, "period of /diagnostics", low=0.05, high=60.0)


#: A sample stamp this close to the node's wall clock is a wall-clock stamp (realtime).
WALL_STAMPS_NS = 3600 * 1_000_000_000


@dataclass(frozen=True)
class FreshSampleSettings(ParameterSet):
    """Realtime only (wall-clock stamps): a controller that fell behind skips samples it
    could only answer with a stale command, which the valve side would reject anyway,
    and does not integrate them either."""

    max_sample_age_s: float = param(
        0.1, "realtime: a sample older than this (its stamp against this node's clock) "
        "when it is taken is skipped (the valve side's max_command_age_s)", low=0.0,
        low_open=True, high=60.0)


@dataclass
class ControlResult:
    u: float
    u_unclamped: float
    status: int = ControllerStatus.STATUS_OK
    message: str = ""
    operating_point_pa: float = float("nan")
    operating_points_pa: tuple = ()
    weights: tuple = ()
    solver_iterations: int = -1
    excitation: float = 0.0


class ControlLoopNode(ManagedNode):
    controller_name = "controller"
    uses_reference_topic = True
    trigger_topic = topics.CHAMBER_PRESSURE
    trigger_type = FluidPressure

    def __init__(self, node_name: str, **node_options):
        super().__init__(node_name, **node_options)
        self._loop = self.declare_set(ControlLoopSettings, dynamic=("reference_timeout_s",),
                                      on_change=self._on_loop_settings)
        self._envelope = self.declare_set(EnvelopeParameters)
        self._freshness = self.declare_set(FreshSampleSettings)

    def configure(self) -> None:
        """The loop's topics and timers from the parameters as they are now, then the
        controller's own core objects (:meth:`configure_law`). The command and the status
        are lifecycle publishers: an inactive controller sends nothing."""
        self.loop: ControlLoopSettings = self._loop.value
        self.envelope: EnvelopeParameters = self._envelope.value
        self.freshness: FreshSampleSettings = self._freshness.value
        sync = self.loop.synchronize_reference
        use_sim_time = self.get_parameter("use_sim_time").value
        self._sync = sync == "always" or (sync == "auto" and use_sim_time)
        self._pub_command = self.create_lifecycle_publisher(
            ValveCommand, topics.VALVE_COMMAND, PROMISED_QOS)
        self._pub_status = self.create_lifecycle_publisher(
            ControllerStatus, topics.CONTROLLER_STATUS, CONTROL_QOS)
        self.create_subscription(self.trigger_type, self.trigger_topic, self._on_pressure,
                                 CONTROL_QOS)
        self._newest_sample_ns = -1
        if self.trigger_topic != topics.CHAMBER_PRESSURE and use_sim_time:
            self.create_subscription(FluidPressure, topics.CHAMBER_PRESSURE,
                                     self._on_sample_seen, CONTROL_QOS)
        if self.uses_reference_topic:
            self.create_subscription(FluidPressure, topics.REFERENCE_PRESSURE,
                                     self._on_reference, CONTROL_QOS)
        else:
            self._sync = False
        self.create_subscription(FluidPressure, topics.SUPPLY_PRESSURE, self._on_supply,
                                 CONTROL_QOS)
        self.create_subscription(ValveOwner, topics.VALVE_OWNER, self._on_owner,
                                 LATCHED_QOS)
        self.diagnostics = diagnostics.Diagnostics(self)
        self.create_timer(self.loop.diagnostics_period_s, self._publish_diagnostics,
                          clock=stamps.steady_clock())
        # the valve side's samples, watched by DDS (realtime: a dead or frozen valve side
        # is reported within three control periods; in lockstep a pause is no fault).
        # Realtime is known from the first sample: wall-clock stamps on a wall clock (an
        # exciter off sim time in a lockstep bench gets sim-time stamps on a wall clock)
        self._use_sim_time = use_sim_time
        self._realtime = False
        self.valve_watch = PeerWatch(self, topics.CHAMBER_PRESSURE, FluidPressure,
                                     on_change=self._on_valve_watch, check_deadline=False,
                                     silence_s=SILENCE_S)
        self._reference: FluidPressure | None = None     # the newest
        self._references = stamps.StampedInbox()          # by stamp (synchronized)
        self._pending: FluidPressure | None = None
        self._last_stamp_ns = -1
        self._last_command: ValveCommand | None = None
        # built once, filled at every step: publish copies them into the middleware
        self._command_msg = ValveCommand(mode=ValveCommand.MODE_NORMAL,
                                         controller=self.controller_name)
        self._status_msg = ControllerStatus(controller=self.controller_name)
        self._sequence = 0
        self._steps = 0
        self._waiting_steps = 0
        self._inactive_samples = 0
        self._last_status = ControllerStatus.STATUS_WAITING
        self._supply_gauge_pa: float | None = None
        self._accepted_reference: float | None = None   # last one within the envelope
        self._refused_references = 0
        self._refusing = False
        self._owner = ""
        self._valve_armed: bool | None = None     # from /brake/valve_owner
        self._handovers = 0
        self._skipped_samples = 0
        self.configure_law()

    def configure_law(self) -> None:
        """Build the controller's core objects from its parameters (at configure)."""

    def activate(self) -> None:
        """In the loop again: the law starts afresh from the next sample (nothing of the
        time before the deactivation is answered or integrated)."""
        self.on_safe_command()
        self._pending = None
        self._last_command = None
        self._publish_diagnostics()

    def deactivate(self) -> None:
        """Out of the loop: nothing is sent (the valve side's watch sees the silence and
        applies its safe state); the law is reset."""
        self.on_safe_command()
        self._pending = None
        self._publish_diagnostics()

    # --- to be implemented by the controller ---------------------------------------
    def control(self, t_s: float, reference_gauge_pa: float,
                measured_gauge_pa: float) -> ControlResult:
        raise NotImplementedError

    def measured_pressure_pa(self, msg) -> float:
        """The absolute chamber pressure of a trigger message."""
        return msg.fluid_pressure

    def reference_gauge_pa(self, value_gauge_pa: float) -> float:
        """The reference the control law gets (a controller may clamp it)."""
        return value_gauge_pa

    def fixed_reference_gauge_pa(self) -> float | None:
        """A constant reference instead of the reference topic (None: use the topic)."""
        return None

    def on_safe_command(self) -> None:
        """Called when the safe command is sent instead of the control law (reset state)."""

    def on_handover(self, measured_gauge_pa: float, last_u: float) -> None:
        """This controller became the valve's command owner after another one, which last
        applied ``last_u`` with the chamber at ``measured_gauge_pa``. A law that can start
        from a command sets its state so that its first output continues it; by default
        the law starts afresh (:meth:`on_safe_command`)."""
        self.on_safe_command()

    # --- inputs -------------------------------------------------------------------
    def _on_loop_settings(self, settings: ControlLoopSettings) -> None:
        self.loop = settings    # the reference timeout, tuned while it runs

    def _on_supply(self, msg: FluidPressure) -> None:
        self._supply_gauge_pa = msg.fluid_pressure - self.loop.atmospheric_pressure_pa

    def _on_owner(self, msg: ValveOwner) -> None:
        becomes = msg.owner == self.controller_name and self._owner != self.controller_name
        was_in_command = self.in_command_said
        self._owner = msg.owner
        self._valve_armed = msg.armed
        if self.in_command_said != was_in_command:
            # at once: a bench session waits for it before it starts the clock, or the
            # first samples of a lockstep run would get the safe command
            self._publish_diagnostics()
        if not becomes or not msg.has_applied_command \
                or msg.last_applied_controller == self.controller_name:
            return  # nothing applied by another controller: the law starts as it is
        self._handovers += 1
        measured = msg.measured_pressure_pa - self.loop.atmospheric_pressure_pa
        self.get_logger().info(
            f"command owner after {msg.previous_owner or 'none'}: starting from "
            f"{measured / PA_PER_BAR:.3f} bar and u = {msg.last_applied_u:.3f}")
        self.on_handover(measured, msg.last_applied_u)

    @property
    def in_command(self) -> bool:
        """Whether this controller's commands are applied, as far as the valve side said
        (nothing said yet: as if they were)."""
        return self._valve_armed is None or (self._valve_armed
                                             and self._owner == self.controller_name)

    @property
    def in_command_said(self) -> bool:
        """Whether the valve side has said that this controller is its armed owner (what
        a bench session waits for before it starts the clock)."""
        return self._valve_armed is not None and self.in_command

    def _on_sample_seen(self, msg: FluidPressure) -> None:
        t_ns = stamps.stamp_ns(msg.header.stamp)
        if t_ns <= self._newest_sample_ns and self._last_command is not None:
            self._pub_command.publish(self._last_command)  # the lockstep loop stalled
        self._newest_sample_ns = max(self._newest_sample_ns, t_ns)

    def _within_envelope(self, reference_gauge_pa: float | None) -> float | None:
        """The reference to follow: one above the envelope is refused (the last accepted
        one is kept, or None: the safe command)."""
        if reference_gauge_pa is None:
            return None
        limit = envelope_limit_gauge_pa(self.envelope, self._supply_gauge_pa)
        if reference_gauge_pa <= limit:
            self._accepted_reference = reference_gauge_pa
            self._refusing = False
            return reference_gauge_pa
        self._refused_references += 1
        if not self._refusing:
            self._refusing = True
            self.get_logger().warning(
                f"reference {reference_gauge_pa / PA_PER_BAR:.3f} bar is above the pressure "
                f"envelope ({limit / PA_PER_BAR:.3f} bar): refused, keeping "
                + ("no reference: safe command" if self._accepted_reference is None else
                   f"{self._accepted_reference / PA_PER_BAR:.3f} bar"))
            self._publish_diagnostics()
        return self._accepted_reference

    def _on_reference(self, msg: FluidPressure) -> None:
        self._reference = msg
        self._references.add(msg)
        if self.active and self._pending is not None and self._reference_ready(self._pending):
            pending, self._pending = self._pending, None
            self._step(pending)

    def _reference_for(self, sample: FluidPressure) -> FluidPressure | None:
        """The reference a sample is answered with: synchronized, the one of its stamp
        (the reference generator may have published the next one already); else the
        newest."""
        if not self._sync:
            return self._reference
        return self._references.for_sample(stamps.stamp_ns(sample.header.stamp))

    def _reference_ready(self, sample: FluidPressure) -> bool:
        return self._reference_for(sample) is not None

    def _on_pressure(self, msg: FluidPressure) -> None:
        if not self.active:
            self._inactive_samples += 1    # inactive: nothing answered, nothing integrated
            return
        t_ns = stamps.stamp_ns(msg.header.stamp)
        if t_ns == self._last_stamp_ns and self._last_command is not None:
            self._pub_command.publish(self._last_command)  # re-published sample
            return
        if t_ns < self._last_stamp_ns:
            return  # older than what was answered already
        age_ns = self.get_clock().now().nanoseconds - t_ns
        if self._last_stamp_ns < 0:
            self._realtime = not self._use_sim_time and abs(age_ns) < WALL_STAMPS_NS
            self.valve_watch.check_deadline(self._realtime)
        if self._realtime and age_ns > self.freshness.max_sample_age_s * 1e9:
            self._skipped_samples += 1   # behind: its command would come too late
            return
        if self._sync and not self._reference_ready(msg):
            self._pending = msg
            return
        self._step(msg)

    # --- one control step -----------------------------------------------------------
    def _step(self, sample: FluidPressure) -> None:
        t_ns = stamps.stamp_ns(sample.header.stamp)
        self._last_stamp_ns = t_ns
        self.trigger_msg = sample
        atm = self.loop.atmospheric_pressure_pa
        measured_abs = self.measured_pressure_pa(sample)
        measured = measured_abs - atm
        reference = self.fixed_reference_gauge_pa()
        reference_msg = self._reference_for(sample) if reference is None else None
        if reference_msg is not None:
            age_s = (t_ns - stamps.stamp_ns(reference_msg.header.stamp)) * 1e-9
            if age_s <= self.loop.reference_timeout_s:
                reference = self.reference_gauge_pa(reference_msg.fluid_pressure - atm)
        reference = self._within_envelope(reference)
        start = time.perf_counter()
        if reference is None or not self.in_command:
            self.on_safe_command()
            result = ControlResult(u=0.0, u_unclamped=0.0,
                                   status=ControllerStatus.STATUS_WAITING,
                                   message="no current reference: safe command"
                                   if self.in_command else "not in command of the valve "
                                   "(disarmed, stopped or another owner): safe command")
            self._waiting_steps += 1
        else:
            result = self.control(t_ns * 1e-9, reference, measured)
        compute_s = time.perf_counter() - start
        supply, exhaust = duties_from_u(result.u, self.loop.pwm_deadband)
        self._sequence += 1
        self._steps += 1
        command = self._command_msg
        command.header.stamp = sample.header.stamp
        command.sequence = self._sequence
        command.u = result.u
        command.supply_duty = supply
        command.exhaust_duty = exhaust
        self._last_command = command
        self._pub_command.publish(command)
        self._last_status = result.status
        status = self._status_msg
        status.header.stamp = sample.header.stamp
        status.sequence = self._sequence
        status.status = result.status
        status.status_message = result.message
        status.compute_time_s = compute_s
        status.reference_pa = (reference + atm) if reference is not None else float("nan")
        status.measured_pressure_pa = measured_abs
        status.u_unclamped = result.u_unclamped
        status.operating_point_pa = result.operating_point_pa
        status.operating_points_pa = list(result.operating_points_pa)
        status.weights = list(result.weights)
        status.solver_iterations = result.solver_iterations
        status.excitation = result.excitation
        self._pub_status.publish(status)
        if self.diagnostics.changed("control loop", self._status_line()[0]):
            self._publish_diagnostics()   # a change of level at once, not a period later

    def _on_valve_watch(self, event: str) -> None:
        if self._realtime and self.valve_watch.fault is not None:
            self.get_logger().error(f"valve side: {self.valve_watch.fault}",
                                    throttle_duration_sec=1.0)
            # the valve side holds the chamber while the loop is cut (its command deadline
            # is as short): what the law counts on its last commands doing does not
            # happen, so it starts afresh from the next sample. A feed-forward that went on
            # crediting its last full-supply command vented 0.9 bar when a 2 s network
            # partition ended during a step (doc/safety.md, section 9)
            self.on_safe_command()
        if self.diagnostics.changed("control loop", self._status_line()[0]):
            self._publish_diagnostics()

    def _status_line(self) -> tuple[int, str]:
        if not self.active:
            return diagnostics.WARN, "inactive (lifecycle): sending nothing"
        if self._realtime and self.valve_watch.fault is not None:
            return diagnostics.ERROR, f"valve side: {self.valve_watch.fault}"
        if self._steps == 0:
            return diagnostics.WARN, "no pressure sample yet"
        if self._refusing:
            return diagnostics.WARN, "reference above the pressure envelope: refused"
        if not self.in_command:
            return diagnostics.WARN, (f"not in command of the valve (owner "
                                      f"{self._owner or 'none'}, "
                                      f"{'armed' if self._valve_armed else 'disarmed'}): "
                                      "sending the safe command")
        if self._last_status == ControllerStatus.STATUS_WAITING:
            return diagnostics.WARN, "no current reference: sending the safe command"
        return diagnostics.OK, "controlling"

    def _publish_diagnostics(self) -> None:
        values = {"steps": self._steps, "steps_without_reference": self._waiting_steps,
                  "synchronize_reference": self._sync,
                  "references_refused_above_envelope": self._refused_references,
                  "valve_owner": self._owner, "valve_armed": bool(self._valve_armed),
                  "in_command": self.in_command_said,
                  "handovers": self._handovers,
                  "skipped_stale_samples": self._skipped_samples,
                  "samples_while_inactive": self._inactive_samples,
                  "lifecycle": "active" if self.active else "inactive"}
        values.update(self.valve_watch.values())
        level, message = self._status_line()
        self.diagnostics.publish([("control loop", level, message, values)])
