"""The gain-scheduled controller of paper section 4 from its parameter files, ROS-free.

``kalman_estimator`` and ``gs_mpc`` must run the same models at the same design points, so
both declare :class:`GainScheduleSettings` (their parameter files give them the same
values) and build their half of the controller with :func:`build_designs`. The same
function gives the offline controller (:func:`offline_controller`) that the comparison,
the robustness runs and the tests close around the ROS-free plant: the arithmetic the
nodes run, without the middleware.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

from airbrake_ros.system import config as config_files
from airbrake_ros.core.models import lpv
from airbrake_ros.core.control.kalman import KalmanParameters
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.parameters import ParameterError, load, param
from airbrake_ros.core.pwm import DEFAULT_DEADBAND
from airbrake_ros.core.control.scheduling import (ControllerDesign, GainScheduledMpc,
                                          SchedulingParameters, designs_from_lpv)


@dataclass(frozen=True)
class GainScheduleSettings:
    lpv_model_path: str = param(
        "lpv_identified.yaml", "LPV model file: absolute, or a name in the package's "
        "config directory (lpv_identified.yaml: this plant; lpv_paper.yaml: Table 1)")
    design_points_bar: list = param([2.0, 3.0, 4.0], "design points of the controllers "
                                    "(bar gauge), section 4.3")
    prediction_horizons: list = param(
        [50.0, 60.0, 68.0], "P per design point (Table 2); overrides prediction_horizon")
    control_horizons: list = param(
        [10.0, 12.0, 14.0], "M per design point (Table 2); overrides control_horizon")


def resolve_model_path(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() else config_files.config_dir() / p


def build_designs(settings: GainScheduleSettings, mpc_common: MpcParameters,
                  kalman: KalmanParameters
                  ) -> tuple[lpv.LpvModel, list[ControllerDesign], Path]:
    """(LPV model, one design per point, model path); ParameterError on bad settings."""
    n = len(settings.design_points_bar)
    for name in ("prediction_horizons", "control_horizons"):
        values = getattr(settings, name)
        if len(values) != n or any(v != int(v) or v < 1 for v in values):
            raise ParameterError(name, f"needs {n} positive whole numbers, one per design "
                                 "point")
    path = resolve_model_path(settings.lpv_model_path)
    try:
        model = lpv.load_lpv(path)
    except (OSError, ValueError) as exc:
        raise ParameterError("lpv_model_path", f"cannot load {path}: {exc}") from None
    mpc = []
    for i in range(n):
        p_i, m_i = int(settings.prediction_horizons[i]), int(settings.control_horizons[i])
        if m_i > p_i:
            raise ParameterError("control_horizons", f"M={m_i} exceeds P={p_i} at "
                                 f"{settings.design_points_bar[i]:g} bar: need M <= P")
        mpc.append(replace(mpc_common, prediction_horizon=p_i, control_horizon=m_i))
    for m in mpc:
        m.validate()
    designs = designs_from_lpv(model, settings.design_points_bar, mpc, [kalman] * n)
    return model, designs, path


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
    sched = replace(sched, **groups[SchedulingParameters])
    for p in (mpc, kalman, sched):
        p.validate()
    _model, designs, _path = build_designs(settings, mpc, kalman)
    return GainScheduledMpc(designs, sched, pwm_deadband=pwm_deadband)
