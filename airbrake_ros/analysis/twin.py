"""The gain-scheduled controller of the offline twin, built from the nodes' parameter files.

``kalman_estimator`` and ``gs_mpc`` build their halves of the controller from their
parameter files (:mod:`airbrake_ros.ros.gain_scheduling`); :func:`offline_controller`
builds the whole controller from the same files with the same functions
(:mod:`airbrake_ros.core.control.designs`), so that the comparison, the robustness runs
and the tests close around the ROS-free plant the arithmetic the nodes run, without the
middleware.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Sequence

from airbrake_ros.core.control.designs import (
    GainScheduleSettings,
    build_designs,
    pilot_relay_controller,
)
from airbrake_ros.core.control.kalman import KalmanParameters
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.control.pilot_kalman import PilotKalmanParameters
from airbrake_ros.core.control.pilot_mpc import PilotMpcParameters, PilotRelayController
from airbrake_ros.core.control.scheduling import GainScheduledMpc, SchedulingParameters
from airbrake_ros.core.parameters import ParameterError, load
from airbrake_ros.core.pwm import DEFAULT_DEADBAND
from airbrake_ros.system import config as config_files
from airbrake_ros.system.lpv_file import load_model_parameter
from airbrake_ros.system.pilot_relay_files import load_pilot_relay

__all__ = ["offline_controller"]

#: The parameter sets of each node's section (the twin's overrides pick their owner).
_GS_MPC_SETS = (GainScheduleSettings, SchedulingParameters, MpcParameters,
                PilotMpcParameters)
_ESTIMATOR_SETS = (KalmanParameters, PilotKalmanParameters)


def offline_controller(param_files: Sequence[str | Path] = (), *,
                       pwm_deadband: float | None = DEFAULT_DEADBAND,
                       supply_gauge_pa: float | None = None, **overrides
                       ) -> GainScheduledMpc | PilotRelayController:
    """Estimator(s) and MPC(s) exactly as the two nodes build them from ``param_files``.

    ``param_files`` default to ``config/gs_mpc.yaml``; the ``gs_mpc`` section gives the
    MPC and scheduling settings, the ``kalman_estimator`` section the filter's.
    ``supply_gauge_pa`` is the supply pressure the nodes would measure (the pilot-relay
    design's pilot stage is built for it; default the valve file's). ``overrides``
    replace single fields of those parameter sets (``move_weight=0.1``,
    ``switching_cost=0.05``, ``lpv_model_path=...``).
    """
    files = list(param_files) or [config_files.path("gs_mpc.yaml")]
    sets = {cls: load(cls, files, "gs_mpc") for cls in _GS_MPC_SETS}
    sets.update({cls: load(cls, files, "kalman_estimator") for cls in _ESTIMATOR_SETS})
    changes: dict[type, dict] = {cls: {} for cls in sets}
    for name, value in overrides.items():
        owner = next((cls for cls in sets if name in cls.__dataclass_fields__), None)
        if owner is None:
            raise ParameterError(name, "is not a parameter of the gain-scheduled "
                                 "controller's nodes")
        changes[owner][name] = value
    sets = {cls: replace(p, **changes[cls]) for cls, p in sets.items()}  # checked again
    settings = sets[GainScheduleSettings]
    if settings.design == "pilot_relay":
        valve, relay, _v, _r = load_pilot_relay(settings.valve_model_path,
                                               settings.relay_model_path)
        return pilot_relay_controller(
            valve, relay, sets[PilotMpcParameters], sets[PilotKalmanParameters],
            supply_gauge_pa=supply_gauge_pa,
            pwm_deadband=DEFAULT_DEADBAND if pwm_deadband is None else pwm_deadband,
            command_delay_s=settings.command_delay_s,
            # the gs_mpc node's own value of the spread (it declares the filter's set too)
            command_delay_noise_s=load(PilotKalmanParameters, files,
                                       "gs_mpc").command_delay_noise_s)
    model, _path = load_model_parameter(settings.lpv_model_path)
    designs = build_designs(settings, model, sets[MpcParameters], sets[KalmanParameters])
    return GainScheduledMpc(designs, sets[SchedulingParameters], pwm_deadband=pwm_deadband)
