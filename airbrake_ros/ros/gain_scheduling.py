"""The parameters of the gain-scheduled controller, declared on ``kalman_estimator`` and
``gs_mpc``; the designs themselves come from :mod:`airbrake_ros.core.control.designs`, the
LPV model file from :mod:`airbrake_ros.system.lpv_file`."""

from __future__ import annotations

from airbrake_ros.core.control.designs import GainScheduleSettings, build_designs
from airbrake_ros.core.control.kalman import KalmanParameters
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.control.scheduling import SchedulingParameters
from airbrake_ros.ros import params as ros_params
from airbrake_ros.system.lpv_file import load_model_parameter


def declare_designs(node):
    """Declare the shared parameters; (LPV model, designs, scheduling parameters, path)."""
    settings = ros_params.declare(node, GainScheduleSettings)
    sched = ros_params.declare(node, SchedulingParameters)
    mpc_common = ros_params.declare(node, MpcParameters)
    kalman = ros_params.declare(node, KalmanParameters)
    model, path = load_model_parameter(settings.lpv_model_path)
    designs = build_designs(settings, model, mpc_common, kalman)
    return model, designs, sched, path
