"""What the launch files in ``launch/`` start, worked out without ROS (they only turn it
into ``launch_ros`` actions): the same nodes with the same ``--ros-args`` as ``airbrake
bench`` and ``airbrake identify`` (:mod:`airbrake_ros.runner.bench_nodes`), plus what a
launch needs because no session calls the owner, arming and start services
(:func:`~airbrake_ros.runner.bench_nodes.standalone_arguments`).
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from airbrake_ros.can.bus import SOCKETCAND_DEFAULT_PORT
from airbrake_ros.runner.bench_nodes import (
    CONTROLLERS,
    NodeSpec,
    bench_nodes,
    node_arguments,
    recorder_node,
    standalone_arguments,
)
from airbrake_ros.runner.experiment import experiment_files, user_files
from airbrake_ros.runner.identification import (
    EXCITER_OWNER,
    point_experiment,
    point_nodes,
    point_recorder_args,
)
from airbrake_ros.runner.session import BenchError
from airbrake_ros.runner.valve_side import ValveSide
from airbrake_ros.system import config as config_files
from airbrake_ros.system.ros_args import namespaced_params_files


@dataclass
class LaunchPlan:
    """Processes of a launch: ``nodes`` (each spec with its complete ``--ros-args``),
    ``commands`` (other processes: name and argv), ``environment`` for all of them."""

    nodes: list[tuple[NodeSpec, list[str]]] = field(default_factory=list)
    commands: list[tuple[str, list[str]]] = field(default_factory=list)
    environment: dict[str, str] = field(default_factory=dict)


def _extra_files(params_file: str) -> list[str]:
    return user_files([params_file] if params_file else [])


def _for_namespace(files: list[str], namespace: str) -> list[str]:
    """The files as the nodes in ``namespace`` are given them (copies keyed ``/**/node``
    in a directory of their own under the system's temporary directory)."""
    if not namespace.strip("/"):
        return files
    return namespaced_params_files(files, tempfile.mkdtemp(prefix="airbrake_launch_"))


def bench_plan(*, bench: str = "sim", controller: str = "pid",
               scenario: str = "paper_steps", clock: str = "realtime",
               params_file: str = "", namespace: str = "", bag: str = "",
               can_port: int = SOCKETCAND_DEFAULT_PORT) -> LaunchPlan:
    """A bench experiment's processes (``bag``: also record into that directory)."""
    if controller not in CONTROLLERS:
        raise BenchError(f"unknown controller '{controller}'; known: "
                         + ", ".join(sorted(CONTROLLERS)))
    valve = ValveSide(bench)
    files = _for_namespace(experiment_files(scenario, valve, _extra_files(params_file)),
                           namespace)
    clock = valve.clock_mode(clock)
    lockstep = clock == "lockstep"
    plan = LaunchPlan()
    if valve.is_can:
        plan.environment["AIRBRAKE_DDS_TRANSPORT"] = valve.selection.dds_transport
        if valve.selection.start_can_hub:
            # a fixed port: a launch cannot hand a port chosen at run time to the nodes
            valve.hub_port = can_port
            plan.commands.append(("can_hub", [
                sys.executable, "-m", "airbrake_ros.cli.can_hub", "--host", "127.0.0.1",
                "--port", str(can_port),
                "--rt-priority", str(valve.selection.hub_rt_priority)]))
    specs = bench_nodes(controller, valve, clock)
    if bag:
        specs.insert(0, recorder_node(Path(bag).resolve(), (), namespace))
    for spec in specs:
        args = node_arguments(spec, files, lockstep, namespace)
        plan.nodes.append((spec, args + standalone_arguments(spec, controller, lockstep)))
    return plan


def identification_plan(*, point_bar: float = 3.0, prbs_magnitude: float | None = None,
                        params_file: str = "", namespace: str = "",
                        bag: str = "") -> LaunchPlan:
    """One operating point's PRBS experiment (what ``airbrake identify`` runs per point;
    ``bag``: recorded as ``airbrake identify --from-bag`` reads it)."""
    exp = point_experiment(point_bar, prbs_magnitude=prbs_magnitude)
    files = _for_namespace([str(config_files.path("plant.yaml"))]
                           + _extra_files(params_file), namespace)
    specs = point_nodes(exp)
    if bag:
        specs.insert(0, recorder_node(Path(bag).resolve(), point_recorder_args(exp),
                                      namespace))
    plan = LaunchPlan()
    for spec in specs:
        args = node_arguments(spec, files, True, namespace)
        plan.nodes.append((spec, args + standalone_arguments(spec, EXCITER_OWNER, True)))
    return plan
