"""``gs_mpc``: the gain-scheduled MPC of paper section 4 as a node.

Acts on every ``StateEstimate`` of ``kalman_estimator`` (stamped like the pressure sample it
estimates) and publishes the command and the status (compute time, solver status and
iterations, the scheduling weights). The design is the parameter files' ``design``
(:mod:`airbrake_ros.core.control.designs`):

* ``pilot_relay`` (default): the MPC of the pilot-relay model
  (:class:`~airbrake_ros.core.control.pilot_mpc.PilotMpc`) on the estimate's pilot and
  chamber pressure, drift and solenoid openings, tracking the reference preview the
  estimate carries (``reference_preview_pa``, the reference generator's
  ``ReferencePreview`` of the sample); its pilot stage is rebuilt when the measured supply
  pressure differs from the one it was built for;
* ``second_order``: the paper's bank of MPCs
  (:class:`~airbrake_ros.core.control.scheduling.ControllerBank`: Eq. 15 in closed form,
  or the constrained QP) on each design point's part of the estimate, blended with the
  estimator's weights.

Safety: a reference outside [0, supply pressure] is clamped, with a warning; if no
estimate has come for ``stale_estimate_periods`` control periods, the safe command (u = 0,
both solenoids closed) is published every period and diagnostics report the fault.
Horizons with M > P or a move weight that is not positive definite stop the node at
start-up (exit code 2, the parameter named; with ``lifecycle_autostart:=false`` the
configure transition fails instead).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from airbrake_msgs.msg import ControllerStatus, StateEstimate, ValveCommand
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header

from airbrake_ros.core.control.mpc import STATUS_ERROR, STATUS_FALLBACK, STATUS_SATURATED
from airbrake_ros.core.control.pilot_kalman import PilotEstimate
from airbrake_ros.core.control.pilot_mpc import PilotMpc
from airbrake_ros.core.control.scheduling import ControllerBank
from airbrake_ros.core.parameters import ParameterSet, param
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics
from airbrake_ros.ros import diagnostics
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.control_loop import ControlLoopNode, ControlResult
from airbrake_ros.ros.executor import run
from airbrake_ros.ros.gain_scheduling import declare_designs

_STATUS = {STATUS_SATURATED: ControllerStatus.STATUS_SATURATED,
           STATUS_FALLBACK: ControllerStatus.STATUS_FALLBACK,
           STATUS_ERROR: ControllerStatus.STATUS_ERROR}

#: Length of the pilot-relay design's state in ``StateEstimate.state``.
_PILOT_STATE_SIZE = 5


@dataclass(frozen=True)
class GsMpcSettings(ParameterSet):
    control_period_s: float = param(0.01, "sample time of the models and the loop",
                                    low=0.001, high=1.0)
    stale_estimate_periods: int = param(5, "control periods without an estimate before "
                                        "the safe command and a fault", low=1, high=10000)
    default_supply_pressure_gauge_pa: float = param(
        5.8e5, "upper clamp of the reference until a supply pressure is received",
        low=0.0, high=2.0e6)


class GsMpcNode(ControlLoopNode):
    controller_name = "gs_mpc"
    trigger_topic = topics.STATE_ESTIMATE
    trigger_type = StateEstimate

    def __init__(self, **node_options):
        super().__init__("gs_mpc", **node_options)
        self._settings = self.declare_set(GsMpcSettings)
        self._load_designs = declare_designs(self, on_mpc_tuning=self._on_mpc_tuning,
                                             declare_set=self.declare_set)
        ros_params.reject_unknown_overrides(self)

    def configure_law(self) -> None:
        """The designs loaded and the MPC built from the parameters as they are now."""
        self.settings = self._settings.value
        self.declared = self._load_designs()
        atm = self.loop.atmospheric_pressure_pa
        self._clamp_supply_gauge_pa = self.settings.default_supply_pressure_gauge_pa
        self._model_supply_gauge_pa: float | None = None   # the pilot stage's supply
        if self.declared.pilot_relay:
            self._build_pilot_relay(None)
            self.points_pa = [p * PA_PER_BAR + atm for p in self.chamber.points]
            what = (f"pilot-relay MPC (P = {self.mpc.P}, {len(self.chamber.points)} "
                    f"design points)")
        else:
            designs = self.declared.designs
            self.sched = self.declared.scheduling
            self.bank = ControllerBank(designs, self.sched)
            self.points_pa = [d.point_bar * PA_PER_BAR + atm for d in designs]
            self.state_sizes = [d.model.order + 1 for d in designs]
            what = (f"gain-scheduled MPC at {[d.point_bar for d in designs]} bar "
                    f"({designs[0].mpc.solver})")
        self._last_estimate_ns: int | None = None
        self._stale = False
        self._clamped = 0
        self.create_timer(self.settings.control_period_s, self._watch_estimate)
        self.get_logger().info(
            f"{what} on {', '.join(str(f) for f in self.declared.files)}")

    def activate(self) -> None:
        self._last_estimate_ns = None     # the silence while inactive is no fault
        self._stale = False
        super().activate()

    def _build_pilot_relay(self, supply_gauge_pa: float | None) -> None:
        self._model_supply_gauge_pa = supply_gauge_pa
        self.stage, self.chamber = self.declared.pilot_relay_models(supply_gauge_pa)
        self.mpc = PilotMpc(
            self.stage, self.chamber, self.declared.pilot_mpc,
            command_delay_s=self.declared.settings.command_delay_s,
            command_delay_noise_s=self.declared.pilot_kalman.command_delay_noise_s)

    def _on_mpc_tuning(self, params) -> None:
        """A weight or bound changed (``ros2 param set``): the MPC is built anew with it,
        on the same pilot stage, and takes over at the next sample."""
        self.declared.pilot_mpc = params
        if self.declared.pilot_relay:
            self._build_pilot_relay(self._model_supply_gauge_pa)
        self.get_logger().info(f"MPC tuning changed: {params}")

    def _on_supply(self, msg: FluidPressure) -> None:
        super()._on_supply(msg)
        supply = msg.fluid_pressure - self.loop.atmospheric_pressure_pa
        self._clamp_supply_gauge_pa = supply
        if self.declared.pilot_relay and self.declared.supply_changed(self.stage, supply):
            self.get_logger().info(f"supply {supply / PA_PER_BAR:.3f} bar: pilot stage "
                                   "rebuilt")
            self._build_pilot_relay(supply)

    def measured_pressure_pa(self, msg: StateEstimate) -> float:
        return msg.predicted_output_pa

    def reference_gauge_pa(self, value_gauge_pa: float) -> float:
        clamped = self._clamp(value_gauge_pa)
        if clamped != value_gauge_pa:
            self._clamped += 1
            self.get_logger().warning(
                f"reference {value_gauge_pa / PA_PER_BAR:.3f} bar outside [0, supply "
                f"{self._clamp_supply_gauge_pa / PA_PER_BAR:.2f}] bar: clamped",
                throttle_duration_sec=1.0)
        return clamped

    def _clamp(self, value_gauge_pa: float) -> float:
        return min(max(value_gauge_pa, 0.0), self._clamp_supply_gauge_pa)

    def control(self, t_s, reference_gauge_pa, measured_gauge_pa) -> ControlResult:
        msg: StateEstimate = self.trigger_msg
        self._last_estimate_ns = self.get_clock().now().nanoseconds
        self._stale = False
        if self.declared.pilot_relay:
            return self._control_pilot_relay(msg, reference_gauge_pa)
        return self._control_second_order(msg, reference_gauge_pa)

    def _control_pilot_relay(self, msg: StateEstimate, reference_gauge_pa: float
                             ) -> ControlResult:
        ok = len(msg.state) == _PILOT_STATE_SIZE and all(math.isfinite(v) for v in msg.state)
        if not ok:
            self.mpc.set_applied_command(0.0)
            return ControlResult(u=0.0, u_unclamped=0.0,
                                 status=ControllerStatus.STATUS_ERROR,
                                 message=f"estimate of {len(msg.state)} values is not a "
                                 "pilot-relay state: safe command")
        atm = self.loop.atmospheric_pressure_pa
        preview = [self._clamp(v - atm) / PA_PER_BAR for v in msg.reference_preview_pa]
        result = self.mpc.step(PilotEstimate.from_state(msg.state),
                               reference_gauge_pa / PA_PER_BAR, preview)
        return ControlResult(
            u=result.u, u_unclamped=result.u, message=result.candidate,
            operating_point_pa=msg.operating_point_pa,
            operating_points_pa=tuple(self.points_pa), weights=tuple(msg.weights),
            solver_iterations=result.qp_solves)

    def _control_second_order(self, msg: StateEstimate, reference_gauge_pa: float
                              ) -> ControlResult:
        states, offset = [], 0
        ok = len(msg.state) == sum(self.state_sizes) and len(msg.weights) == len(
            self.state_sizes)
        for size in self.state_sizes:
            states.append(list(msg.state[offset:offset + size]) if ok else None)
            offset += size
        weights = list(msg.weights) if ok else [1.0 / len(self.state_sizes)] * len(
            self.state_sizes)
        finite = ok and all(math.isfinite(v) for v in msg.state)
        u, statuses, results, status, messages = self.bank.step(
            states, reference_gauge_pa / PA_PER_BAR, weights, measured_ok=finite)
        # the MPCs continue from the command they computed (integral action through the
        # dead band); the estimator takes the realised one from the ValveCommand duties
        self.bank.set_applied_input(u, weights, self.sched.bumpless)
        iterations = sum(r.iterations for r in results if r is not None and r.iterations > 0)
        if not ok:
            messages.append(f"estimate of {len(msg.state)} values / {len(msg.weights)} "
                            "weights does not match the designs")
        return ControlResult(
            u=u, u_unclamped=u, status=_STATUS.get(status, ControllerStatus.STATUS_OK),
            message="; ".join(messages), operating_point_pa=msg.operating_point_pa,
            operating_points_pa=tuple(self.points_pa), weights=tuple(weights),
            solver_iterations=iterations if any(
                r is not None and r.iterations >= 0 for r in results) else -1)

    def on_safe_command(self) -> None:
        if self.declared.pilot_relay:
            self.mpc.set_applied_command(0.0)
        else:
            self.bank.set_applied_input(0.0, [1.0] * len(self.state_sizes))

    def on_handover(self, measured_gauge_pa: float, last_u: float) -> None:
        if self.declared.pilot_relay:
            # the estimator follows the applied duties: the plan alone starts afresh
            self.mpc.set_applied_command(last_u)
        else:
            self.on_safe_command()

    def _watch_estimate(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._last_estimate_ns is None or not self.active:
            return  # nothing yet: the start is not a fault
        periods = (now - self._last_estimate_ns) * 1e-9 / self.settings.control_period_s
        if periods <= self.settings.stale_estimate_periods:
            return
        if not self._stale:
            self._stale = True
            self.get_logger().error(f"no state estimate for {periods:.0f} periods: safe "
                                    "command")
        self.on_safe_command()
        self._publish_safe_command()

    def _publish_safe_command(self) -> None:
        self._sequence += 1
        header = Header(stamp=self.get_clock().now().to_msg())
        self._pub_command.publish(ValveCommand(
            header=header, sequence=self._sequence, u=0.0, supply_duty=0.0,
            exhaust_duty=0.0, mode=ValveCommand.MODE_NORMAL, controller=self.controller_name))
        self._pub_status.publish(ControllerStatus(
            header=header, sequence=self._sequence, controller=self.controller_name,
            status=ControllerStatus.STATUS_WAITING,
            status_message="state estimate stale: safe command", solver_iterations=-1))
        self.diagnostics.publish([("gs_mpc", diagnostics.ERROR, "state estimate stale: safe "
                                   "command", {"reference_clamped": self._clamped})])


def main(args=None) -> int:
    return run(GsMpcNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
