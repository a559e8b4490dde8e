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
    MANAGED,
    NodeSpec,
    bench_nodes,
    node_arguments,
    recorder_node,
    session_arguments,
    standalone_arguments,
    transition_stages,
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

#: Who takes the managed nodes through their lifecycle in a launch: ``autostart`` (each
#: node configures and activates itself), ``launch`` (they start unconfigured and the
#: launch drives them, :class:`LifecycleSequencer`), ``manual`` (they stay unconfigured
#: for ``ros2 lifecycle set``).
LIFECYCLE_MODES = ("autostart", "launch", "manual")


@dataclass
class LaunchPlan:
    """Processes of a launch: ``nodes`` (each spec with its complete ``--ros-args``),
    ``commands`` (other processes: name and argv), ``environment`` for all of them;
    ``managed``: the nodes the launch itself takes through their lifecycle."""

    nodes: list[tuple[NodeSpec, list[str]]] = field(default_factory=list)
    commands: list[tuple[str, list[str]]] = field(default_factory=list)
    environment: dict[str, str] = field(default_factory=dict)
    lifecycle: str = "autostart"

    def is_driven(self, spec: NodeSpec) -> bool:
        """Whether the launch drives ``spec``'s lifecycle (a LifecycleNode action)."""
        return self.lifecycle == "launch" and spec.executable in MANAGED


class LifecycleSequencer:
    """The transitions a launch requests of its managed nodes, as their states arrive.

    Every node is configured at once; once all are inactive they are activated stage
    after stage (``LIFECYCLE_STAGES``: the estimator, then the controllers, then the valve
    side), a stage once the one before is wholly active, as ``airbrake bench`` does. A
    node that fails a transition stops the sequence (``stopped`` says which; the node's
    log says why).
    """

    def __init__(self, executables):
        self.states = {e: "unconfigured" for e in executables if e in MANAGED}
        self.stopped = ""
        self._requested: set[tuple[str, str]] = set()

    def start(self) -> list[tuple[str, str]]:
        """``(executable, transition)`` requests at launch: configure every node."""
        return self._request([(e, "configure") for e in self.states])

    def on_state(self, executable: str, state: str) -> list[tuple[str, str]]:
        """``executable`` reached ``state`` (the label of a transition event's goal state,
        primary or intermediate); the requests that are due now."""
        if executable not in self.states or self.stopped:
            return []
        previous, self.states[executable] = self.states[executable], state
        if (state, previous) == ("unconfigured", "configuring"):
            self.stopped = f"{executable} failed to configure"
        elif state in ("finalized", "errorprocessing") or (state, previous) == (
                "inactive", "activating"):
            self.stopped = f"{executable} failed to activate" if state == "inactive" \
                else f"{executable} went to {state}"
        if self.stopped or any(s not in ("inactive", "active")
                               for s in self.states.values()):
            return []
        for stage in transition_stages(list(self.states), "activate"):
            if any(self.states[e] != "active" for e in stage):
                return self._request([(e, "activate") for e in stage
                                      if self.states[e] == "inactive"])
        return []

    def _request(self, requests: list[tuple[str, str]]) -> list[tuple[str, str]]:
        """Each request once (several events can find the same stage due)."""
        due = [r for r in requests if r not in self._requested]
        self._requested.update(due)
        return due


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
               can_port: int = SOCKETCAND_DEFAULT_PORT,
               lifecycle: str = "autostart") -> LaunchPlan:
    """A bench experiment's processes (``bag``: also record into that directory;
    ``lifecycle``: one of :data:`LIFECYCLE_MODES`)."""
    _check_lifecycle(lifecycle)
    if controller not in CONTROLLERS:
        raise BenchError(f"unknown controller '{controller}'; known: "
                         + ", ".join(sorted(CONTROLLERS)))
    valve = ValveSide(bench)
    files = _for_namespace(experiment_files(scenario, valve, _extra_files(params_file)),
                           namespace)
    clock = valve.clock_mode(clock)
    lockstep = clock == "lockstep"
    plan = LaunchPlan(lifecycle=lifecycle)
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
        plan.nodes.append((spec, args + standalone_arguments(spec, controller, lockstep)
                           + _lifecycle_arguments(spec, lifecycle)))
    return plan


def _check_lifecycle(lifecycle: str) -> None:
    if lifecycle not in LIFECYCLE_MODES:
        raise BenchError(f"unknown lifecycle mode '{lifecycle}'; known: "
                         + ", ".join(LIFECYCLE_MODES))


def _lifecycle_arguments(spec: NodeSpec, lifecycle: str) -> list[str]:
    """A managed node that is not to start itself starts unconfigured."""
    return [] if lifecycle == "autostart" else session_arguments(spec)


def identification_plan(*, point_bar: float = 3.0, prbs_magnitude: float | None = None,
                        params_file: str = "", namespace: str = "",
                        bag: str = "", lifecycle: str = "autostart") -> LaunchPlan:
    """One operating point's PRBS experiment (what ``airbrake identify`` runs per point;
    ``bag``: recorded as ``airbrake identify --from-bag`` reads it; ``lifecycle``: one of
    :data:`LIFECYCLE_MODES`)."""
    _check_lifecycle(lifecycle)
    exp = point_experiment(point_bar, prbs_magnitude=prbs_magnitude)
    files = _for_namespace([str(config_files.path("plant.yaml"))]
                           + _extra_files(params_file), namespace)
    specs = point_nodes(exp)
    if bag:
        specs.insert(0, recorder_node(Path(bag).resolve(), point_recorder_args(exp),
                                      namespace))
    plan = LaunchPlan(lifecycle=lifecycle)
    for spec in specs:
        args = node_arguments(spec, files, True, namespace)
        plan.nodes.append((spec, args + standalone_arguments(spec, EXCITER_OWNER, True)
                           + _lifecycle_arguments(spec, lifecycle)))
    return plan
