"""The parameters of the gain-scheduled controller, declared on ``kalman_estimator`` and
``gs_mpc`` (the designs themselves come from :mod:`airbrake_ros.analysis.gain_schedule`)."""

from __future__ import annotations

from airbrake_ros.ros import params as ros_params
from airbrake_ros.core.control.kalman import KalmanParameters
from airbrake_ros.core.control.mpc import MpcParameters
from airbrake_ros.core.control.scheduling import SchedulingParameters
from airbrake_ros.analysis.gain_schedule import GainScheduleSettings, build_designs


def declare_designs(node):
    """Declare the shared parameters; (LPV model, designs, scheduling parameters, path)."""
    settings = ros_params.declare(node, GainScheduleSettings)
    sched = ros_params.declare(node, SchedulingParameters)
    mpc_common = ros_params.declare(node, MpcParameters)
    kalman = ros_params.declare(node, KalmanParameters)
    model, designs, path = build_designs(settings, mpc_common, kalman)
    return model, designs, sched, path
