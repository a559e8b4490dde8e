"""Which node processes a bench runs, with which arguments: the one definition.

``airbrake bench`` (:mod:`airbrake_ros.runner.experiment` through
:mod:`airbrake_ros.runner.session`), ``airbrake identify`` and the launch files in
``launch/`` start the same executables with the same ``--ros-args``, from here:

* :func:`bench_nodes`: the valve side (``plant_sim``, or ``can_bridge`` and
  ``valve_emulator``), the controller's nodes and ``reference_generator``;
* :func:`node_arguments`: a node's ``--ros-args``: the parameter files (later ones win),
  simulated time in lockstep for every node but the simulator (it makes the clock), the
  bench's namespace (and ``/clock`` in it), the node's own arguments;
* :func:`recorder_node`: ``mcap_recorder`` into a bag directory (in a namespace: that
  namespace's topics only, so that two benches in one domain record their own);
* :func:`standalone_arguments`: what a launch file adds because nobody calls the
  services that ``airbrake bench`` calls (owner, arming, start): the valve side starts
  armed with the controller as its owner and the loop starts by itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from airbrake_ros.interface import topics

#: The node processes of each controller option: (process name, executable). The option
#: is also the controller's name in its commands (``ValveCommand.controller``): the bench
#: makes it the valve side's command owner.
CONTROLLERS = {
    "pid": [("pid_controller", "pid_controller")],
    "gs_mpc": [("kalman_estimator", "kalman_estimator"), ("gs_mpc", "gs_mpc")],
}

#: Topics a controller option publishes besides the bench's (``topics.RECORDED``): the
#: recorder must have matched them too before the clock starts, or it misses the first.
CONTROLLER_TOPICS = {"pid": (), "gs_mpc": (topics.STATE_ESTIMATE,)}

#: The executables that make the valve side (they answer the owner and arming services).
VALVE_SIDE = ("plant_sim", "can_bridge")
#: The managed (lifecycle) nodes (ros/managed.py), each named as its executable. A launch
#: file lets them configure and activate themselves (lifecycle_autostart, their default);
#: ``airbrake bench`` starts them unconfigured and drives the transitions
#: (:func:`session_arguments`).
MANAGED = VALVE_SIDE + ("pid_controller", "kalman_estimator", "gs_mpc", "prbs_exciter")
#: The order in which the managed nodes become active: what a node needs is active before
#: it: the estimator before the MPC that reads its estimate, the controllers before the
#: valve side that watches their commands. Deactivation goes the other way: the valve side
#: first (its safe state, before the controllers fall silent), the estimator last (the MPC
#: never runs on a missing estimate). Configure, cleanup and shutdown go to all at once.
LIFECYCLE_STAGES = (("kalman_estimator",), ("pid_controller", "gs_mpc", "prbs_exciter"),
                    VALVE_SIDE)
RECORDER = "mcap_recorder"
#: ``airbrake bench --compose``: the loop's nodes in one process of this module
#: (``bench_container``, one executor), the recorder in its own.
CONTAINER = "bench_container"
CONTAINER_MODULE = "airbrake_ros.nodes.bench_container"
#: The executables the container can load (its ``NODE_CLASSES``; the CAN bench's are not).
COMPOSABLE = ("plant_sim", "pid_controller", "reference_generator", "kalman_estimator",
              "gs_mpc", "prbs_exciter", "mcap_recorder")


@dataclass
class NodeSpec:
    """A node process: ``name`` (its log and manifest name), executable, extra --ros-args."""

    name: str
    executable: str
    ros_args: list[str] = field(default_factory=list)


def bench_nodes(controller: str, valve, clock: str) -> list[NodeSpec]:
    """The nodes of one experiment besides the recorder, in their start order, on the
    valve side ``valve`` (a :class:`~airbrake_ros.runner.valve_side.ValveSide`)."""
    lockstep = clock == "lockstep"
    plant_args = ["-p", f"clock_mode:={clock}"]
    if lockstep:
        plant_args += ["-p", "autostart:=false", "-p", "start_min_subscribers:=2"]
    nodes = valve.nodes(plant_args)      # [plant_sim] or [can_bridge, valve_emulator]
    nodes += [NodeSpec(name, exe) for name, exe in CONTROLLERS[controller]]
    nodes.append(NodeSpec("reference_generator", "reference_generator",
                          [] if lockstep else ["-p", "autostart:=false"]))
    return nodes


def node_arguments(spec: NodeSpec, params_files, lockstep: bool,
                   namespace: str = "/") -> list[str]:
    """The complete ``--ros-args`` of ``spec`` in a bench."""
    args = [a for f in params_files for a in ("--params-file", str(f))]
    if spec.executable != "plant_sim":
        args += ["-p", f"use_sim_time:={'true' if lockstep else 'false'}"]
    ns = topics.normalize_namespace(namespace)
    if ns != "/":
        args += ["-r", f"__ns:={ns}"] + topics.clock_remap(ns)
    return args + spec.ros_args


def session_arguments(spec: NodeSpec) -> list[str]:
    """What a bench session appends to a managed node's arguments: start unconfigured, the
    session configures and activates it (and deactivates it at the end)."""
    return ["-p", "lifecycle_autostart:=false"] if spec.executable in MANAGED else []


def transition_stages(executables, transition: str) -> list[list[str]]:
    """The managed ones of ``executables`` in the groups that take ``transition``
    together, in order (:data:`LIFECYCLE_STAGES`); empty groups left out."""
    managed = [e for e in executables if e in MANAGED]
    if transition not in ("activate", "deactivate"):
        return [managed] if managed else []
    stages = [[e for e in managed if e in stage] for stage in LIFECYCLE_STAGES]
    if transition == "deactivate":
        stages.reverse()
    return [stage for stage in stages if stage]


def recorder_node(bag_dir, extra_args=(), namespace: str = "/") -> NodeSpec:
    """``mcap_recorder`` writing ``bag_dir``."""
    args = ["-p", f"output_directory:={bag_dir}"]
    ns = topics.normalize_namespace(namespace)
    if ns != "/":
        args += ["-p", f"topic_regex:=^{ns}/"]
    return NodeSpec(RECORDER, RECORDER, args + list(extra_args))


def standalone_arguments(spec: NodeSpec, owner: str, lockstep: bool) -> list[str]:
    """The arguments a launch file appends to ``spec`` (later ``-p`` win): the valve side
    armed for ``owner`` from the start, the loop starting by itself."""
    if spec.executable in VALVE_SIDE:
        args = ["-p", "arm_at_start:=true", "-p", f"command_owner:={owner}"]
        if spec.executable == "plant_sim" and lockstep:
            # the controller's (or estimator's) subscription alone starts the clock
            args += ["-p", "autostart:=true", "-p", "start_min_subscribers:=1"]
        return args
    if spec.executable == "reference_generator" and not lockstep:
        return ["-p", "autostart:=true"]
    return []


def container_arguments(specs: list[NodeSpec], params_files, lockstep: bool,
                        namespace: str = "/") -> list[str]:
    """The command line of a ``bench_container`` holding ``specs``: per node
    ``--node EXE --ros-args`` and the arguments it would get as its own process."""
    args: list[str] = []
    for spec in specs:
        args += ["--node", spec.executable, "--ros-args",
                 *node_arguments(spec, params_files, lockstep, namespace),
                 *session_arguments(spec)]
    return args
