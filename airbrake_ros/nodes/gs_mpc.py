"""``gs_mpc``: the gain-scheduled MPC of paper section 4 as a node.

Acts on every ``StateEstimate`` of ``kalman_estimator`` (stamped like the pressure sample it
estimates): splits it into each design point's MPC state, runs the active MPCs
(``airbrake_ros.core.control.scheduling.ControllerBank``: Eq. 15 in closed form, or the
constrained QP with OSQP) with the estimator's weights, publishes the blended command and
the status (compute time, solver status and iterations, active weights).

Safety: a reference outside [0, supply pressure] is clamped, with a warning; if no
estimate has come for ``stale_estimate_periods`` control periods, the safe command (u = 0,
both solenoids closed) is published every period and diagnostics report the fault.
Horizons with M > P or a move weight that is not positive definite stop the node at
start-up (exit code 2, the parameter named).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from airbrake_msgs.msg import ControllerStatus, StateEstimate, ValveCommand
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header

from airbrake_ros.core.control.mpc import STATUS_ERROR, STATUS_FALLBACK, STATUS_SATURATED
from airbrake_ros.core.control.scheduling import ControllerBank
from airbrake_ros.core.parameters import ParameterSet, param
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics
from airbrake_ros.ros import diagnostics
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.control_loop import ControlLoopNode, ControlResult
from airbrake_ros.ros.executor import run
from airbrake_ros.ros.gain_scheduling import declare_designs
from airbrake_ros.ros.qos import CONTROL_QOS

_STATUS = {STATUS_SATURATED: ControllerStatus.STATUS_SATURATED,
           STATUS_FALLBACK: ControllerStatus.STATUS_FALLBACK,
           STATUS_ERROR: ControllerStatus.STATUS_ERROR}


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

    def __init__(self):
        super().__init__("gs_mpc")
        self.settings = ros_params.declare(self, GsMpcSettings)
        self.model, designs, self.sched, self.model_path = declare_designs(self)
        ros_params.reject_unknown_overrides(self)
        self.bank = ControllerBank(designs, self.sched)
        self.points_pa = [d.point_bar * PA_PER_BAR + self.loop.atmospheric_pressure_pa
                          for d in designs]
        self.state_sizes = [d.model.order + 1 for d in designs]
        self._supply_gauge_pa = self.settings.default_supply_pressure_gauge_pa
        self.create_subscription(FluidPressure, topics.SUPPLY_PRESSURE, self._on_supply,
                                 CONTROL_QOS)
        self._last_estimate_ns: int | None = None
        self._stale = False
        self._clamped = 0
        self.create_timer(self.settings.control_period_s, self._watch_estimate)
        self.get_logger().info(
            f"gain-scheduled MPC at {[d.point_bar for d in designs]} bar "
            f"({designs[0].mpc.solver}) on {self.model_path}")

    def _on_supply(self, msg: FluidPressure) -> None:
        self._supply_gauge_pa = msg.fluid_pressure - self.loop.atmospheric_pressure_pa

    def measured_pressure_pa(self, msg: StateEstimate) -> float:
        return msg.predicted_output_pa

    def reference_gauge_pa(self, value_gauge_pa: float) -> float:
        clamped = min(max(value_gauge_pa, 0.0), self._supply_gauge_pa)
        if clamped != value_gauge_pa:
            self._clamped += 1
            self.get_logger().warning(
                f"reference {value_gauge_pa / PA_PER_BAR:.3f} bar outside [0, supply "
                f"{self._supply_gauge_pa / PA_PER_BAR:.2f}] bar: clamped",
                throttle_duration_sec=1.0)
        return clamped

    def control(self, t_s, reference_gauge_pa, measured_gauge_pa) -> ControlResult:
        msg: StateEstimate = self.trigger_msg
        self._last_estimate_ns = self.get_clock().now().nanoseconds
        self._stale = False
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
        self.bank.set_applied_input(0.0, [1.0] * len(self.state_sizes))

    def _watch_estimate(self) -> None:
        now = self.get_clock().now().nanoseconds
        if self._last_estimate_ns is None:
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
