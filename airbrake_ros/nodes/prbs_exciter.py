"""``prbs_exciter``: holds an operating point with a P controller and adds a PRBS.

The excitation of the paper's section 3.2: a proportional controller keeps the chamber at
``operating_point_gauge_bar`` and the held PRBS (``airbrake_ros.core.ident.prbs``) is added to
its output, u = Kp (p_op - y) + prbs(k). For the first ``settling_s`` the PRBS is off so
that the loop reaches the operating point; then ``preroll_s`` of the end of the sequence
bring the loop into its periodic steady state, and ``excitation_periods`` whole periods
follow, after which u is the P control alone again. Command (and status) sequence number
s belongs to excitation sample k = s - 1 - settling steps - pre-roll steps; k = 0 starts
the first whole period. The excitation of every step is published in
``ControllerStatus.excitation`` so that the identification finds it in the bag. Works on
any bench: simulator or CAN bridge.
"""

from __future__ import annotations

from dataclasses import dataclass

from airbrake_msgs.msg import ControllerStatus

from airbrake_ros.core.ident.prbs import PrbsParameters, PrbsSignal
from airbrake_ros.core.parameters import ParameterSet, param
from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.control_loop import ControlLoopNode, ControlResult
from airbrake_ros.ros.executor import run


@dataclass(frozen=True)
class ExcitationSettings(ParameterSet):
    operating_point_gauge_bar: float = param(4.0, "chamber pressure held during the "
                                             "experiment (bar gauge)", low=0.0, high=20.0)
    kp_per_bar: float = param(0.3, "gain of the P controller that holds the operating "
                              "point", low=0.0, low_open=True, high=100.0)
    settling_s: float = param(2.0, "P control alone before the PRBS starts (discarded by "
                              "the identification)", low=0.0, high=600.0)
    preroll_s: float = param(3.0, "PRBS before the recorded periods (the tail of the "
                             "sequence), so that they start in periodic steady state",
                             low=0.0, high=600.0)
    excitation_periods: int = param(1, "PRBS periods applied after the pre-roll", low=1,
                                    high=100)


class PrbsExciterNode(ControlLoopNode):
    controller_name = "prbs"
    uses_reference_topic = False

    def __init__(self, **node_options):
        super().__init__("prbs_exciter", **node_options)
        self.excitation = ros_params.declare(self, ExcitationSettings)
        self.prbs_params = ros_params.declare(self, PrbsParameters)
        ros_params.reject_unknown_overrides(self)
        self.prbs = PrbsSignal(self.prbs_params)
        self._step_index = 0
        ts = self.prbs_params.output_period_s
        self._first_step = (round(self.excitation.settling_s / ts)
                            + round(self.excitation.preroll_s / ts))
        self._preroll_steps = round(self.excitation.preroll_s / ts)
        self._excited_steps = self.excitation.excitation_periods * self.prbs.period_samples
        self.get_logger().info(
            f"PRBS order {self.prbs_params.prbs_order} ({self.prbs_params.prbs_variant}), "
            f"+/-{self.prbs_params.prbs_magnitude}, K={self.prbs.hold_samples}, period "
            f"{self.prbs.period_s:.2f} s, at {self.excitation.operating_point_gauge_bar} bar")

    def fixed_reference_gauge_pa(self) -> float:
        return self.excitation.operating_point_gauge_bar * PA_PER_BAR

    def control(self, t_s, reference_gauge_pa, measured_gauge_pa) -> ControlResult:
        k = self._step_index - self._first_step
        self._step_index += 1
        active = -self._preroll_steps <= k < self._excited_steps
        prbs = self.prbs(k) if active else 0.0
        u_p = self.excitation.kp_per_bar * (reference_gauge_pa - measured_gauge_pa) / PA_PER_BAR
        u_unclamped = u_p + prbs
        u = min(max(u_unclamped, -1.0), 1.0)
        return ControlResult(
            u=u, u_unclamped=u_unclamped, excitation=prbs,
            status=(ControllerStatus.STATUS_SATURATED if u != u_unclamped
                    else ControllerStatus.STATUS_OK))


def main(args=None) -> int:
    return run(PrbsExciterNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
