"""Identification at one operating point: plant_sim in lockstep held at ``point_bar`` by
prbs_exciter (a P controller plus the paper's PRBS), the experiment ``airbrake identify``
runs per point. ``bag:=DIR`` records what ``airbrake identify --from-bag DIR`` reads.

    ros2 launch airbrake_ros identification.launch.py point_bar:=2.0 bag:=bags/point_2bar
"""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_actions import identification_description  # noqa: E402


def generate_launch_description():
    return identification_description()
