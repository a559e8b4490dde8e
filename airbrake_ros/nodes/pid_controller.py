"""``pid_controller``: the baseline PID (the paper's Eq. 1 with a bench engineer's aids) as a
node.

A thin layer: :class:`~airbrake_ros.ros.control_loop.ControlLoopNode` handles topics,
timing and the PWM rule; the control law is :class:`airbrake_ros.core.control.pid.PidController`.
The gains are dynamic parameters (validated with the same ranges when changed). A managed
node (:mod:`airbrake_ros.ros.managed`): configure builds the PID, an inactive PID sends
nothing.
"""

from __future__ import annotations

from airbrake_msgs.msg import ControllerStatus

from airbrake_ros.core.control.pid import PidController, PidParameters
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.control_loop import ControlLoopNode, ControlResult
from airbrake_ros.ros.executor import run


class PidControllerNode(ControlLoopNode):
    controller_name = "pid"

    def __init__(self, **node_options):
        super().__init__("pid_controller", **node_options)
        self._gains = self.declare_set(PidParameters, dynamic=True, on_change=self._on_gains)
        ros_params.reject_unknown_overrides(self)

    def configure_law(self) -> None:
        params = self._gains.value
        # the feed-forward and the hold trims work with the loop's own PWM dead band and
        # atmosphere
        self.pid = PidController(params, pwm_deadband=self.loop.pwm_deadband,
                                 atmospheric_pressure_pa=self.loop.atmospheric_pressure_pa)
        self.get_logger().info(
            f"PID: Kp={params.kp_per_bar}/bar Ki={params.ki_per_bar_s}/(bar s) "
            f"Kd={params.kd_s_per_bar} s/bar Ts={params.sample_time_s} s, "
            f"feed-forward {params.feedforward_gain}, hold band {params.hold_band_bar} bar")

    def _on_gains(self, params: PidParameters) -> None:
        self.pid.params = params  # keep the state: a gain change must not bump
        self.get_logger().info(f"PID gains changed: {params}")

    def on_safe_command(self) -> None:
        self.pid.reset()

    def control(self, t_s, reference_gauge_pa, measured_gauge_pa) -> ControlResult:
        # the sample's time: in real time a late sample means the last command lasted
        # longer, which the feed-forward accounts for
        out = self.pid.step(measured_gauge_pa / PA_PER_BAR, reference_gauge_pa / PA_PER_BAR,
                            t_s)
        return ControlResult(
            u=out.u, u_unclamped=out.u_unclamped,
            status=(ControllerStatus.STATUS_SATURATED if out.saturated
                    else ControllerStatus.STATUS_OK))


def main(args=None) -> int:
    return run(PidControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
