"""The gain-scheduled controller of the offline twin, built from the nodes' parameter files.

``kalman_estimator`` and ``gs_mpc`` build their halves of the controller from their
parameter files (:mod:`airbrake_ros.ros.gain_scheduling`); :func:`offline_controller`
builds the whole controller from the same files with the same functions
(:func:`airbrake_ros.core.control.designs.build_designs`), so that the comparison, the
robustness runs and the tests close around the ROS-free plant the arithmetic the nodes run,
without the middleware.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Sequence

from airbrake_ros.core.control.designs import GainScheduleSettings, build_designs
from airbrake_ros.core.control.kalman import KalmanParameters
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.control.scheduling import GainScheduledMpc, SchedulingParameters
from airbrake_ros.core.parameters import ParameterError, load
from airbrake_ros.core.pwm import DEFAULT_DEADBAND
from airbrake_ros.system import config as config_files
from airbrake_ros.system.lpv_file import load_model_parameter

__all__ = ["offline_controller"]


def offline_controller(param_files: Sequence[str | Path] = (), *,
                       pwm_deadband: float | None = DEFAULT_DEADBAND,
                       **overrides) -> GainScheduledMpc:
    """Estimators and MPCs exactly as the two nodes build them from ``param_files``.

    ``param_files`` default to ``config/gs_mpc.yaml``; the ``gs_mpc`` section gives the
    MPC and scheduling settings, the ``kalman_estimator`` section the filter's.
    ``overrides`` replace single MPC or Kalman fields (``move_weight=0.1``,
    ``process_noise_variance=1e-3``, ...) or the LPV model (``lpv_model_path=...``).
    """
    files = list(param_files) or [config_files.path("gs_mpc.yaml")]
    settings = load(GainScheduleSettings, files, "gs_mpc")
    sched = load(SchedulingParameters, files, "gs_mpc")
    mpc = load(MpcParameters, files, "gs_mpc")
    kalman = load(KalmanParameters, files, "kalman_estimator")
    groups = {GainScheduleSettings: {}, MpcParameters: {}, KalmanParameters: {},
              SchedulingParameters: {}}
    for name, value in overrides.items():
        owner = next((cls for cls in groups if name in cls.__dataclass_fields__), None)
        if owner is None:
            raise ParameterError(name, "is not a gain-schedule, MPC, Kalman or scheduling "
                                 "parameter")
        groups[owner][name] = value
    settings = replace(settings, **groups[GainScheduleSettings])
    mpc = replace(mpc, **groups[MpcParameters])
    kalman = replace(kalman, **groups[KalmanParameters])
    sched = replace(sched, **groups[SchedulingParameters])  # replace() checks each set
    model, _path = load_model_parameter(settings.lpv_model_path)
    designs = build_designs(settings, model, mpc, kalman)
    return GainScheduledMpc(designs, sched, pwm_deadband=pwm_deadband)
