"""``plant_sim``: the nonlinear valve and brake chamber simulator, as the valve driver.

Publishes what the bench's sensors and the valve driver would (chamber and supply pressure,
valve state, diagnostics) and applies the solenoid duties of ``ValveCommand`` messages
through the same :class:`~airbrake_ros.core.valve_driver.ValveDriver` rules as the real
valve (rejection of bad commands, safe state on timeout, the holding loop, the pressure
envelope), behind the valve side's protection (:class:`~airbrake_ros.ros.valve_side.
ValveSideSafety`: arming, the one command owner, fresh commands only, the emergency stop;
doc/safety.md).

A managed node (:mod:`airbrake_ros.ros.managed`, doc/safety.md section 10): configure
builds the plant, the driver and the gate from the parameters; while inactive the safe
state is applied (disarmed), no sample is published and the realtime physics goes on;
``lifecycle_autostart`` (default true) configures and activates it at start.

Clock modes:

``realtime``
    A wall-clock timer publishes a sample every ``sensor_period_s`` and advances the plant
    by the elapsed wall time in ``integration_step_s`` steps.
``lockstep``
    The node owns the simulated time: it publishes ``/clock`` and a sample, waits for the
    command that answers it (``header.stamp`` equal to the sample's), advances exactly
    ``control_period_s`` and repeats. A sample that gets no answer within
    ``lockstep_republish_s`` of wall time is published again (a subscriber that matched
    late may have missed it), so the loop cannot dead-lock on discovery. Only the command
    owner's answer advances the time (applied, or rejected when disarmed or stopped: the
    safe or stop state is then what the plant gets for that period); another
    controller's answer is rejected and counted, and the plant waits for the owner.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass

from airbrake_msgs.msg import ValveCommand as ValveCommandMsg
from airbrake_msgs.msg import ValveState
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.plant import PlantParameters, ValvePlant
from airbrake_ros.core.safety import CommandGate, CommandGateParameters, EnvelopeParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.core.valve_driver import (
    MODE_BY_NAME,
    MODE_NAMES,
    ValveCommand,
    ValveDriver,
    ValveDriverParameters,
)
from airbrake_ros.interface import topics
from airbrake_ros.ros import diagnostics, stamps
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.executor import run
from airbrake_ros.ros.managed import ManagedNode
from airbrake_ros.ros.qos import CLOCK_QOS, CONTROL_QOS, PeerWatch
from airbrake_ros.ros.valve_side import ValveSideSafety, create_valve_side_publishers, gated
from airbrake_ros.system.realtime import set_realtime_priority_all_threads

#: Rejections within this long (wall time) make the diagnostics WARN; older ones are only
#: counted, so that one past rejection does not hide the next fault's change of level.
REJECTIONS_RECENT_S = 1.0


@dataclass(frozen=True)
class SimulatorSettings(ParameterSet):
    clock_mode: str = param("realtime", "realtime (wall-clock timers) or lockstep "
                            "(advance one control period per command, publish /clock)",
                            choices=("realtime", "lockstep"))
    integration_step_s: float = param(0.001, "integration step of the nonlinear model "
                                      "(paper section 5: 1 ms)", low=1e-5, high=0.01)
    control_period_s: float = param(0.01, "lockstep: simulated time per command",
                                    low=0.001, high=1.0)
    sensor_period_s: float = param(0.01, "realtime: period of the pressure samples",
                                   low=0.001, high=1.0)
    sensor_noise_std_pa: float = param(0.0, "standard deviation of white noise added to "
                                       "the published chamber pressure", low=0.0,
                                       high=1.0e5)
    noise_seed: int = param(1, "seed of the sensor noise generator", low=0, high=2**31 - 1)
    initial_chamber_pressure_gauge_pa: float = param(
        0.0, "chamber (and pilot) pressure at start, at rest", low=0.0, high=2.0e6)
    autostart: bool = param(True, "lockstep: start by itself once start_min_subscribers "
                            "match; false = wait for the ~/start service")
    start_min_subscribers: int = param(1, "lockstep: chamber pressure subscribers that "
                                       "must match before the first sample", low=0,
                                       high=100)
    lockstep_republish_s: float = param(0.5, "lockstep: wall time after which an "
                                        "unanswered sample is published again",
                                        low=0.01, high=60.0)
    diagnostics_period_s: float = param(1.0, "period of /diagnostics", low=0.05,
                                        high=60.0)
    state_publish_every: int = param(1, "publish supply pressure and valve state with "
                                     "every n-th pressure sample (1 = all)", low=1,
                                     high=10000)
    realtime_priority: int = param(
        0, "realtime: SCHED_FIFO priority of every thread of the node (needs root; 0: "
        "normal scheduling): the valve's electronics have a processor of their own, so "
        "its watch, e-stop and samples must not wait for the bench computer's load",
        low=0, high=99)
    command_watch_s: float = param(
        0.025, "realtime: the safe state when the owner's last accepted command is this "
        "old, on a timer of its own (not at the next sample), while a controller that "
        "promises its period (DDS deadline and liveliness) is alive; 0 = off (DDS's 30 ms "
        "deadline and the driver's command_timeout_s remain)", low=0.0, high=1.0)


class PlantSimNode(ManagedNode):
    def __init__(self, **node_options):
        super().__init__("plant_sim", **node_options)
        self._settings = self.declare_set(SimulatorSettings)
        self._plant_params = self.declare_set(PlantParameters)
        # the safe state and the command timeout are tuned while it runs (post-set)
        self._driver_params = self.declare_set(ValveDriverParameters, dynamic=True,
                                               on_change=self._on_driver_params)
        self._envelope_params = self.declare_set(EnvelopeParameters)
        self._gate_params = self.declare_set(CommandGateParameters)
        ros_params.reject_unknown_overrides(self)
        ros_params.keep_time_source(self, "it keeps the bench's time: /clock in lockstep, "
                                    "wall-clock timers in realtime")

    def configure(self) -> None:
        """The plant, the valve driver and the gate from the parameters as they are now;
        the topics, services and timers. The realtime physics runs from here on (the
        chamber does not stop while the node is inactive: the safe state holds it)."""
        self.settings: SimulatorSettings = self._settings.value
        self.plant_params: PlantParameters = self._plant_params.value
        self.driver = ValveDriver(self._driver_params.value, self._envelope_params.value)
        self.gate = CommandGate(self._gate_params.value)
        s = self.settings
        if s.clock_mode == "lockstep":
            steps = s.control_period_s / s.integration_step_s
            if abs(steps - round(steps)) > 1e-9:
                raise ParameterError(
                    "control_period_s", f"must be a whole multiple of integration_step_s "
                    f"({s.integration_step_s})")
        if s.initial_chamber_pressure_gauge_pa > self.plant_params.supply_pressure_gauge_pa:
            raise ParameterError(
                "initial_chamber_pressure_gauge_pa",
                f"must not exceed supply_pressure_gauge_pa="
                f"{self.plant_params.supply_pressure_gauge_pa}")

        self.plant = ValvePlant(self.plant_params, dt_s=s.integration_step_s)
        self.plant.reset(chamber_pressure_pa=self.plant_params.atmospheric_pressure_pa
                         + s.initial_chamber_pressure_gauge_pa)
        self._rng = random.Random(s.noise_seed)
        self._steps_per_period = round(s.control_period_s / s.integration_step_s)

        self._pub_pressure, self._pub_supply, self._pub_state = \
            create_valve_side_publishers(self)
        self._sub_command = self.create_subscription(
            ValveCommandMsg, topics.VALVE_COMMAND, self._on_command, CONTROL_QOS)
        self.command_watch = PeerWatch(self, topics.VALVE_COMMAND, ValveCommandMsg,
                                       on_change=self._on_command_watch,
                                       check_deadline=s.clock_mode == "realtime")
        self.diagnostics = diagnostics.Diagnostics(self)
        self.create_timer(s.diagnostics_period_s, self._publish_diagnostics)

        self._running = False
        self._start_requested = False
        self._inactive_commands = 0
        self._sample_stamp_ns = 0
        self._sample_wall_ns = 0
        self._ignored_commands = 0
        self._republished = 0
        self._samples = 0
        self._last_rejection_ns = -(2**62)      # wall clock of the last rejection
        self._recent_foreign: set[str] = set()  # foreign senders rejected lately
        self._watch_timer = None                # realtime: command_watch_s (own schedule)
        self.safety = ValveSideSafety(
            self, self.gate, on_change=self._on_safety_change,
            measured_pressure_pa=lambda: self.plant.chamber_pressure_pa,
            reset_faults=self.driver.reset_over_pressure,
            blocking_fault=lambda: (self.driver.envelope.describe()
                                    if self.driver.envelope.blocking else None))
        self._on_safety_change("start")
        if s.clock_mode == "lockstep":
            self._pub_clock = self.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
            self.create_service(Trigger, "~/start", self._on_start)
            self.create_timer(0.05, self._lockstep_watchdog)
        else:
            self._last_wall_ns = self.get_clock().now().nanoseconds
            self._time_offset_ns = self._last_wall_ns
            self.create_timer(s.sensor_period_s, self._realtime_tick)
            self._running = True
            why = set_realtime_priority_all_threads(s.realtime_priority)
            if why:
                self.get_logger().warning(why)
            if s.command_watch_s > 0.0:   # reset by every accepted command (_submit)
                # on a clock of its own: rclpy's EventsExecutor manages timers per clock,
                # and a reset of a timer makes it look again at every timer of that clock,
                # dispatching a ready one a second time when its first dispatch is still
                # queued: the sensor tick then ran twice and skipped a period (measured,
                # doc/performance.md section 7)
                self._watch_timer = self.create_timer(s.command_watch_s,
                                                      self._on_command_watch_timer,
                                                      clock=stamps.steady_clock())
                self._watch_timer.cancel()
                self._watch_reset_ns = 0      # monotonic time of its last reset
        self.get_logger().info(
            f"plant_sim ready: {s.clock_mode}, supply "
            f"{self.plant_params.supply_pressure_gauge_pa / PA_PER_BAR:.2f} bar gauge, "
            f"safe state {self.driver.params.safe_state}, {self.gate.describe()}")

    def activate(self) -> None:
        """The samples are published again and commands accepted; armed again only when
        the node starts armed (arm_at_start), else the arm service arms it."""
        if self.gate.params.arm_at_start:
            self.gate.arm()
        self.safety.notify("activated")
        if self.settings.clock_mode == "lockstep" and self._running:
            self._publish_sample()      # the loop goes on from the sample it stopped at

    def deactivate(self) -> None:
        """The safe state at once, as disarming does (the valve side stays disarmed)."""
        self.gate.disarm()
        self.safety.notify("deactivated")

    def cleanup(self) -> None:
        self.plant = self.driver = self.gate = self.safety = None

    def _on_driver_params(self, params: ValveDriverParameters) -> None:
        self.driver.params = params   # configured only (ros/managed.py)
        self.get_logger().info(f"valve driver: safe state {params.safe_state}, command "
                               f"timeout {params.command_timeout_s} s")

    # --- lockstep -----------------------------------------------------------------
    def _on_start(self, request, response):
        self._start_requested = True
        response.success = True
        response.message = "lockstep start requested"
        return response

    def _lockstep_watchdog(self) -> None:
        now_wall = self.get_clock().now().nanoseconds
        if not self.active:
            return   # inactive: the simulated time stands still
        if not self._running:
            wanted = self.settings.autostart or self._start_requested
            matched = self._pub_pressure.get_subscription_count()
            if wanted and matched >= self.settings.start_min_subscribers:
                self._running = True
                self.get_logger().info(f"lockstep started with {matched} subscribers")
                self._publish_sample()
            return
        if now_wall - self._sample_wall_ns > self.settings.lockstep_republish_s * 1e9:
            self._republished += 1
            self._publish_sample()

    def _on_command(self, msg: ValveCommandMsg) -> None:
        stamp_ns = stamps.stamp_ns(msg.header.stamp)
        cmd = ValveCommand(u=msg.u, supply_duty=msg.supply_duty,
                           exhaust_duty=msg.exhaust_duty, mode=msg.mode,
                           sequence=msg.sequence, controller=msg.controller,
                           stamp_ns=stamp_ns)
        if not self.active:
            self._inactive_commands += 1   # inactive: the safe state, nothing applied
            return
        if self.settings.clock_mode == "lockstep":
            if not self._running or stamp_ns != self._sample_stamp_ns:
                self._ignored_commands += 1  # answers an older sample (a re-publication)
                return
            if msg.controller != self.gate.owner:
                self._reject(cmd, self.gate.check(gated(msg)))  # the owner's answer advances
                return
            self._submit(cmd, gated(msg))
            self._advance(self._steps_per_period)
            self._publish_sample()
            self._report_if_changed()
        else:
            # realtime: the plant up to now with what was applied, the command from now on
            # (as a valve applies it when it arrives, and its expiry counts from then)
            self._integrate_to_now()
            if self._submit(cmd, gated(msg)):
                # the watch counts from this command; as DDS's watch, only while a
                # controller that promises its period is there (a test or `ros2 topic pub`
                # promises nothing: the driver's command_timeout_s alone applies)
                if self._watch_timer is not None and self.command_watch.alive > 0:
                    self._watch_timer.reset()
                    self._watch_reset_ns = time.monotonic_ns()
                if self.driver.mode != MODE_BY_NAME["normal"]:
                    self._apply_now()             # the end of a safe state, shown at once

    def _submit(self, cmd: ValveCommand, judged) -> bool:
        """Judge and apply ``cmd``; whether it was applied."""
        reason = self.gate.check(judged) or self.driver.submit(cmd, self.plant.time_s)
        if reason is None:
            self.gate.applied(judged)
            return True
        self._reject(cmd, reason)
        return False

    def _on_command_watch_timer(self) -> None:
        """Realtime: the owner's last accepted command is command_watch_s old: the safe
        state from this instant (the plant integrated up to now first), shown at once.

        A call decided before the last reset (rclpy's EventsExecutor queues the call when
        the timer is due and does not look again before making it) finds the last command
        younger than the watch: the watch goes on from that command."""
        young_s = (time.monotonic_ns() - self._watch_reset_ns) * 1e-9
        if young_s < self.settings.command_watch_s - 1e-3:
            self._watch_timer.reset()     # the call moved its schedule: from now again
            self._watch_reset_ns = time.monotonic_ns()
            return
        self._watch_timer.cancel()    # until the next accepted command resets it
        if not self.active or self.safety.forced_state(self.driver.params.safe_state) \
                or self.driver.forced is not None or self.driver.accepted_count == 0:
            return
        self._integrate_to_now()
        watch_ms = self.settings.command_watch_s * 1e3
        self.driver.time_out(f"no command on {topics.VALVE_COMMAND} for {watch_ms:.0f} ms")
        self._apply_now()

    def _reject(self, cmd: ValveCommand, reason: str) -> None:
        now = self.get_clock().now().nanoseconds
        if now - self._last_rejection_ns >= REJECTIONS_RECENT_S * 1e9:
            self._recent_foreign = set()
        self._last_rejection_ns = now
        if cmd.controller != self.gate.owner:
            self._recent_foreign.add(cmd.controller or "(unnamed)")
        self.get_logger().warning(
            f"rejected valve command #{cmd.sequence} of '{cmd.controller}': {reason} "
            f"(u={cmd.u}, supply={cmd.supply_duty}, exhaust={cmd.exhaust_duty}, "
            f"mode={cmd.mode})", throttle_duration_sec=1.0)
        self._report_if_changed()

    def _on_command_watch(self, event: str) -> None:
        """DDS says the controllers went silent or one died: in realtime the safe state at
        once (not after command_timeout_s); a restarted controller counts from 1 again."""
        if event == "lost":
            self.gate.forget_sequences()
        fault = self.command_watch.fault
        if fault is not None and self.settings.clock_mode == "realtime" and self._running \
                and self.safety.forced_state(self.driver.params.safe_state) is None:
            self._integrate_to_now()   # the safe state from this instant on, not the tick's
            if self.driver.forced is None:
                self.driver.force(self.driver.params.safe_mode, fault)
            self._apply_now()
            return
        self._report_if_changed()

    def _on_safety_change(self, event: str) -> None:
        """Apply the gate's state to the driver at once: in realtime the plant is first
        integrated up to now with what was applied until now, and the new state starts at
        this instant (reported at once: the mode in diagnostics is the one applied)."""
        realtime = self.settings.clock_mode == "realtime" and self._running
        if realtime:
            self._integrate_to_now()
        forced = self.safety.forced_state(self.driver.params.safe_state)
        if forced is not None:
            self.driver.force(MODE_BY_NAME[forced[0]], forced[1])
        elif event in ("armed", "reset"):
            self.driver.force(self.driver.params.safe_mode,
                              f"{event}: waiting for the owner's next command")
        if realtime:   # the driver's output at this instant (the next step's, unchanged)
            self.driver.output(self.plant.time_s, self.plant.chamber_pressure_gauge_pa,
                               self.plant_params.supply_pressure_gauge_pa,
                               self.plant.pilot_pressure_gauge_pa)
            if self.active:
                self._publish_state(self.get_clock().now().nanoseconds)
        self._publish_diagnostics()

    def _apply_now(self) -> None:
        """Realtime, after a change of what is applied (the plant is integrated up to
        now): the driver's mode at this instant, published at once in a valve state
        stamped now when it changed (not with the next sample, up to a period later), and
        reported."""
        before = self.driver.mode
        self.driver.output(self.plant.time_s, self.plant.chamber_pressure_gauge_pa,
                           self.plant_params.supply_pressure_gauge_pa,
                           self.plant.pilot_pressure_gauge_pa)
        if self.active and self.driver.mode != before:
            self._publish_state(self.get_clock().now().nanoseconds)
        self._report_if_changed()

    # --- realtime -----------------------------------------------------------------
    def _integrate_to_now(self) -> int:
        """Realtime: advance the plant by the wall time elapsed; the clock now (ns)."""
        now = self.get_clock().now().nanoseconds
        steps = int((now - self._last_wall_ns) / (self.settings.integration_step_s * 1e9))
        if steps > 0:
            self._advance(min(steps, 1000))  # beyond 1 s late, skip rather than stall
            self._last_wall_ns += int(steps * self.settings.integration_step_s * 1e9)
        return now

    def _realtime_tick(self) -> None:
        now = self._integrate_to_now()
        if self.active:     # inactive: the physics goes on, the samples are not published
            self._publish_sample(stamp_ns=now)
        self._report_if_changed()

    # --- shared -------------------------------------------------------------------
    def _advance(self, steps: int) -> None:
        plant, driver = self.plant, self.driver
        supply_gauge = self.plant_params.supply_pressure_gauge_pa
        for _ in range(steps):
            supply, exhaust, _mode = driver.output(
                plant.time_s, plant.chamber_pressure_gauge_pa, supply_gauge,
                plant.pilot_pressure_gauge_pa)
            plant.step(supply, exhaust)

    def _publish_sample(self, stamp_ns: int | None = None) -> None:
        plant = self.plant
        lockstep = stamp_ns is None
        if lockstep:
            stamp_ns = round(plant.time_s * 1e9)
        self._sample_stamp_ns = stamp_ns
        self.gate.observe_sample(stamp_ns)
        self._sample_wall_ns = self.get_clock().now().nanoseconds
        stamp = stamps.to_time_msg(stamp_ns)
        noise = self.settings.sensor_noise_std_pa
        measured = plant.chamber_pressure_pa + (self._rng.gauss(0.0, noise) if noise else 0.0)
        self._pub_pressure.publish(FluidPressure(
            header=Header(stamp=stamp, frame_id="brake_chamber"), fluid_pressure=measured,
            variance=noise * noise))
        if lockstep:
            # after the sample, which the loop waits for: the reference generator has
            # published this tick's reference a period ahead (lockstep_lead_s)
            self._pub_clock.publish(Clock(clock=stamp))
        self._samples += 1
        if (self._samples - 1) % self.settings.state_publish_every:
            return
        self._pub_supply.publish(FluidPressure(
            header=Header(stamp=stamp, frame_id="supply"), fluid_pressure=plant.supply_pressure_pa,
            variance=0.0))
        self._publish_state(stamp_ns)

    def _publish_state(self, stamp_ns: int) -> None:
        """The valve state now, stamped ``stamp_ns`` (a sample's, or the instant a change
        of the applied mode took effect)."""
        plant, stamp = self.plant, stamps.to_time_msg(stamp_ns)
        mode = self.driver.mode
        self._pub_state.publish(ValveState(
            header=Header(stamp=stamp, frame_id="valve"), supply_opening=plant.supply_opening,
            exhaust_opening=plant.exhaust_opening,
            pilot_pressure_pa=plant.pilot_pressure_pa,
            spool_position_m=plant.spool_position_m,
            chamber_volume_m3=plant.chamber_volume_m3,
            chamber_temperature_k=plant.chamber_temperature_k,
            pushrod_stroke_m=plant.pushrod_stroke_m, mode=mode,
            last_command_sequence=self.driver.last_sequence,
            rejected_commands=min(2**32 - 1, self.driver.rejected_count
                                  + self.gate.rejected_count)))

    def _status_line(self) -> tuple[int, str]:
        """The level and message of the valve side now (cheap: judged at every event)."""
        d, g = self.driver, self.gate
        mode = MODE_NAMES[d.mode]
        if not self.active:
            return diagnostics.WARN, f"inactive (lifecycle): safe state {mode}"
        if g.emergency_stop is not None:
            return diagnostics.ERROR, f"{g.describe()}: {mode}; reset needed"
        if d.envelope.blocking:
            return diagnostics.ERROR, d.envelope.describe()
        if not g.armed:
            return diagnostics.WARN, f"disarmed: safe state {mode}"
        if not g.owner:
            return diagnostics.WARN, f"no command owner: safe state {mode}"
        if d.accepted_count == 0:
            return diagnostics.WARN, f"no command yet: safe state {mode}"
        if d.timed_out:   # the driver's command_timeout_s, or the command watch's reason
            return diagnostics.ERROR, f"{d.reason}: safe state {mode}"
        watch = self.command_watch.fault
        if watch is not None and self.settings.clock_mode == "realtime":
            return diagnostics.ERROR, f"{watch}: safe state {mode}"
        if d.forced is not None:
            return diagnostics.WARN, f"{d.forced}: safe state {mode}"
        rejected = d.rejected_count + g.rejected_count
        recent = self.get_clock().now().nanoseconds - self._last_rejection_ns \
            < REJECTIONS_RECENT_S * 1e9
        if recent and self._recent_foreign:
            names = ", ".join(sorted(self._recent_foreign))
            return diagnostics.WARN, (f"commands of {names} rejected: the owner is "
                                      f"{g.owner}")
        if recent:
            return diagnostics.WARN, f"{rejected} commands rejected"
        # rejections long past stay counted in the values, not in the level
        return diagnostics.OK, "commands applied" + (f" ({rejected} rejected before)"
                                                     if rejected else "")

    def _report_if_changed(self) -> None:
        """A level change is reported at once, not at the next diagnostics period."""
        if self.diagnostics.changed("valve driver", self._status_line()[0]):
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        d, g = self.driver, self.gate
        values = {"mode": MODE_NAMES[d.mode], "reason": d.reason, "armed": g.armed,
                  "owner": g.owner, "emergency_stop": g.describe() if g.emergency_stop
                  else "", "envelope": d.envelope.state,
                  "envelope_limit_gauge_bar": f"{d.envelope.limit_gauge_pa / PA_PER_BAR:.3f}",
                  "over_pressure_trips": d.envelope.trips,
                  "accepted_commands": d.accepted_count,
                  "rejected_commands": d.rejected_count + g.rejected_count,
                  "ignored_stale_commands": self._ignored_commands,
                  "ignored_while_inactive": self._inactive_commands,
                  "lifecycle": "active" if self.active else "inactive",
                  "republished_samples": self._republished,
                  "sim_time_s": f"{self.plant.time_s:.3f}",
                  "chamber_pressure_gauge_bar":
                      f"{self.plant.chamber_pressure_gauge_pa / PA_PER_BAR:.4f}"}
        values.update({f"rejected_{k}": v for k, v in (d.rejected + g.rejected).items()})
        values.update({f"rejected_sender:{k}": v for k, v in g.foreign_senders.items()})
        values.update(self.command_watch.values())
        level, message = self._status_line()
        self.diagnostics.publish([("valve driver", level, message, values)])


def main(args=None) -> int:
    return run(PlantSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
