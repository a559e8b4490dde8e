"""The controller designs of the gain-scheduled MPC (paper section 4.3).

``kalman_estimator`` and ``gs_mpc`` must run the same models at the same design points, so
both declare :class:`GainScheduleSettings` (their parameter files give them the same
values) and build their half of the controller from the functions here; the offline
controller of the comparison and the tests is built by the same functions.

``design`` chooses the models:

* ``pilot_relay`` (the default, ``doc/mpc.md`` section 11): the pilot-relay model of
  :mod:`airbrake_ros.core.models.pilot_relay`, its first-principles pilot stage from the
  valve's parameter file at the measured supply pressure and its relay-chamber table
  identified at design points from 0 bar to near supply (:func:`build_pilot_relay`);
* ``second_order``: the paper's single-input second-order models (Eq. 3, Eq. 5) of an LPV
  file at a few design points, one MPC and Kalman filter each, blended (section 4.3),
  as below (:func:`build_designs`).

At design point :math:`p_i` the model is the LPV model's Eq. 3 model there,
``model.at(p_i)`` (the identified one at an identified point, the interpolated one
between points), in the realisation of Eq. 5; the MPC of that point gets the horizons
:math:`P_i`, :math:`M_i` of Table 2, everything else is common to the points.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

from airbrake_ros.core.control.kalman import (
    TABLE2_PER_POINT,
    KalmanParameters,
    table2_gain_preset,
)
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.control.pilot_kalman import PilotKalmanParameters, PilotRelayEstimator
from airbrake_ros.core.control.pilot_mpc import PilotMpc, PilotMpcParameters, PilotRelayController
from airbrake_ros.core.control.scheduling import ControllerDesign
from airbrake_ros.core.models.lpv import LpvModel
from airbrake_ros.core.models.pilot_relay import (
    PilotStage,
    RelayChamberModel,
    RelayChamberParameters,
    pilot_stage,
)
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.pwm import DEFAULT_DEADBAND
from airbrake_ros.core.units import PA_PER_BAR

__all__ = ["GainScheduleSettings", "DESIGNS", "horizons_per_point", "designs_from_lpv",
           "build_designs", "build_pilot_relay", "pilot_relay_controller"]

#: The choices of ``design``.
DESIGNS = ("pilot_relay", "second_order")


@dataclass(frozen=True)
class GainScheduleSettings(ParameterSet):
    """Which models the controllers use, where they are, and (second order) the design
    points and horizons."""

    design: str = param(
        "pilot_relay", "pilot_relay: the pilot-relay model (doc/mpc.md 11); second_order: "
        "the paper's Eq. 3/5 models of lpv_model_path at design_points_bar", choices=DESIGNS)
    valve_model_path: str = param(
        "plant.yaml", "pilot_relay: the valve's parameter file (section plant_sim), whose "
        "pilot stage the model is: absolute, or a name in the package's config directory")
    relay_model_path: str = param(
        "relay_chamber_identified.yaml", "pilot_relay: the identified relay-chamber table")
    lpv_model_path: str = param(
        "lpv_identified.yaml", "LPV model file: absolute, or a name in the package's "
        "config directory (lpv_identified.yaml: this plant; lpv_paper.yaml: Table 1)")
    design_points_bar: list = param([2.0, 3.0, 4.0], "second_order: design points of the "
                                    "controllers (bar gauge), section 4.3")
    prediction_horizons: list = param(
        [50.0, 60.0, 68.0], "P per design point (Table 2); overrides prediction_horizon")
    control_horizons: list = param(
        [10.0, 12.0, 14.0], "M per design point (Table 2); overrides control_horizon")
    command_delay_s: float = param(
        0.0, "pilot_relay: how long after its sample a command reaches the valve (the "
        "previous command acts until then), in the estimator's and the MPC's prediction; "
        "0 on the lockstep bench, the CAN path's median latency on the CAN bench "
        "(config/controllers_can.yaml); at most one period (0.01 s)", low=0.0, high=0.01)


def horizons_per_point(settings: GainScheduleSettings,
                       mpc_common: MpcParameters) -> list[MpcParameters]:
    """``mpc_common`` with the horizons (P_i, M_i) of each design point.

    Raises :class:`~airbrake_ros.core.parameters.ParameterError` naming the list when it
    does not hold one positive whole number per point, or when M_i > P_i.
    """
    n = len(settings.design_points_bar)
    for name in ("prediction_horizons", "control_horizons"):
        values = getattr(settings, name)
        if len(values) != n or any(v != int(v) or v < 1 for v in values):
            raise ParameterError(name, f"needs {n} positive whole numbers, one per design "
                                 "point")
    mpc = []
    for i in range(n):
        p_i, m_i = int(settings.prediction_horizons[i]), int(settings.control_horizons[i])
        if m_i > p_i:
            raise ParameterError("control_horizons", f"M={m_i} exceeds P={p_i} at "
                                 f"{settings.design_points_bar[i]:g} bar: need M <= P")
        # replace() checks the new set (ranges, then M <= P) as any construction does
        mpc.append(replace(mpc_common, prediction_horizon=p_i, control_horizon=m_i))
    return mpc


def designs_from_lpv(model: LpvModel, points_bar: Sequence[float],
                     mpc_params: Sequence[MpcParameters],
                     kalman_params: Sequence[KalmanParameters]) -> list[ControllerDesign]:
    """One design per point: ``model.at(point)`` in the Eq. 5 realisation of
    :meth:`~airbrake_ros.core.models.second_order.SecondOrderModel.to_state_space`, the
    identified model itself at an identified point, the interpolated one between points.
    """
    if not (len(points_bar) == len(mpc_params) == len(kalman_params)):
        raise ValueError(f"{len(points_bar)} design points need as many MPC and Kalman "
                         f"parameter sets, got {len(mpc_params)} and {len(kalman_params)}")
    designs = []
    for point, mpc_p, kf_p in zip(points_bar, mpc_params, kalman_params):
        realisation = model.at(float(point) * PA_PER_BAR).to_state_space()
        designs.append(ControllerDesign(float(point), realisation, mpc_p, kf_p))
    return designs


def build_designs(settings: GainScheduleSettings, model: LpvModel,
                  mpc_common: MpcParameters,
                  kalman: KalmanParameters) -> list[ControllerDesign]:
    """One design per point of ``settings`` on ``model``; ParameterError on bad settings.

    ``kalman.fixed_gain_preset == "paper_table2"`` gives each point its own Table 2 gain
    (paper section 5: one Kalman gain L per reference pressure).
    """
    mpc = horizons_per_point(settings, mpc_common)
    kalmans = [kalman] * len(mpc)
    if kalman.fixed_gain_preset == TABLE2_PER_POINT:
        kalmans = [replace(kalman, fixed_gain_preset=table2_gain_preset(float(p)))
                   for p in settings.design_points_bar]
    return designs_from_lpv(model, settings.design_points_bar, mpc, kalmans)


def build_pilot_relay(valve: PlantParameters, relay: RelayChamberParameters, *,
                      supply_gauge_pa: float | None = None, sample_time_s: float = 0.01,
                      pwm_deadband: float = DEFAULT_DEADBAND
                      ) -> tuple[PilotStage, RelayChamberModel]:
    """The pilot-relay model: the pilot stage of ``valve`` at the supply pressure
    ``supply_gauge_pa`` (the measured one; default the file's) and the relay-chamber
    lag of ``relay`` at the same supply (:meth:`RelayChamberParameters.at_supply`)."""
    if supply_gauge_pa is not None and supply_gauge_pa != valve.supply_pressure_gauge_pa:
        valve = replace(valve, supply_pressure_gauge_pa=float(supply_gauge_pa))
    relay = relay.at_supply(valve, valve.supply_pressure_gauge_pa / PA_PER_BAR)
    return (pilot_stage(valve, sample_time_s, pwm_deadband),
            RelayChamberModel(relay, sample_time_s))


def pilot_relay_controller(valve: PlantParameters, relay: RelayChamberParameters,
                           mpc: PilotMpcParameters, kalman: PilotKalmanParameters, *,
                           supply_gauge_pa: float | None = None,
                           pwm_deadband: float = DEFAULT_DEADBAND,
                           command_delay_s: float = 0.0,
                           command_delay_noise_s: float | None = None
                           ) -> PilotRelayController:
    """Estimator and MPC of the pilot-relay design in one object (the offline twin);
    ``command_delay_s``: :attr:`GainScheduleSettings.command_delay_s`;
    ``command_delay_noise_s``: the delay's spread the MPC plans with (the gs_mpc node's
    own ``command_delay_noise_s``; default the estimator's)."""
    stage, chamber = build_pilot_relay(valve, relay, supply_gauge_pa=supply_gauge_pa,
                                       pwm_deadband=pwm_deadband)
    return PilotRelayController(
        PilotRelayEstimator(stage, chamber, kalman, command_delay_s=command_delay_s),
        PilotMpc(stage, chamber, mpc, command_delay_s=command_delay_s,
                 command_delay_noise_s=(kalman.command_delay_noise_s
                                        if command_delay_noise_s is None
                                        else command_delay_noise_s)),
        pwm_deadband=pwm_deadband)
