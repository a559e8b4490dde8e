"""The launch actions of this package's launch files (imported by them; not a launch file).

What to start comes from airbrake_ros.runner.launch_plan, the process set of ``airbrake
bench`` and ``airbrake identify``; here it becomes launch_ros Nodes (package airbrake_ros,
so ``<prefix>/lib/airbrake_ros/<executable>``) and ExecuteProcess actions, every one of
them stopped by Ctrl-C (SIGINT, then SIGTERM and SIGKILL after launch's timeouts).

With ``lifecycle:=launch`` the managed nodes are launch_ros LifecycleNodes that start
unconfigured, and the launch takes them through configure and activate in the bench's
order (airbrake_ros.runner.launch_plan.LifecycleSequencer), driven by their
``transition_event``s: the launch's standard lifecycle events (ChangeState,
OnStateTransition) work on them as on any LifecycleNode.
"""
import os

from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    EmitEvent,
    ExecuteProcess,
    LogInfo,
    OpaqueFunction,
    RegisterEventHandler,
    SetEnvironmentVariable,
)
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from launch_ros.events.lifecycle import ChangeState
from lifecycle_msgs.msg import Transition

from airbrake_ros.can.bus import SOCKETCAND_DEFAULT_PORT
from airbrake_ros.runner.bench_nodes import CONTROLLERS
from airbrake_ros.runner.launch_plan import (
    LifecycleSequencer,
    bench_plan,
    identification_plan,
)

COMMON = (
    ("params_file", "", "a ROS 2 parameter file overriding any node's parameters"),
    ("namespace", "", "the bench's namespace: its topics, services and diagnostics"),
    ("domain_id", "", "ROS_DOMAIN_ID of every process (empty: the environment's)"),
    ("bag", "", "record into this directory with mcap_recorder (empty: no recording)"),
    ("lifecycle", "autostart", "who takes the managed nodes through their lifecycle: "
     "autostart (each node itself), launch (this launch, in the bench's order), manual "
     "(nobody: they wait unconfigured for ros2 lifecycle set)"),
)
BENCH = (
    ("controller", "pid", "the controller: " + ", ".join(sorted(CONTROLLERS))),
    ("scenario", "paper_steps", "a name in config/scenarios/ or a scenario parameter file"),
) + COMMON
CLOCK = (("clock", "realtime",
          "realtime (wall-clock timers) or lockstep (plant_sim makes /clock)"),)
CAN = (("can_port", str(SOCKETCAND_DEFAULT_PORT),
        "TCP port on 127.0.0.1 of the loopback CAN hub"),)
IDENTIFICATION = (
    ("point_bar", "3.0", "the operating point, bar gauge"),
    ("prbs_magnitude", "", "PRBS magnitude (empty: the default of airbrake identify)"),
) + COMMON


def _values(context, arguments) -> dict[str, str]:
    return {name: LaunchConfiguration(name).perform(context) for name, _, _ in arguments}


def _actions(plan, value, what):
    actions = [SetEnvironmentVariable(k, v) for k, v in plan.environment.items()]
    if value["domain_id"]:
        actions.append(SetEnvironmentVariable("ROS_DOMAIN_ID", value["domain_id"]))
        if plan.lifecycle == "launch":
            # launch's own ROS node, which drives the lifecycles, is created later in this
            # process from its environment: it has to join the nodes' domain
            os.environ["ROS_DOMAIN_ID"] = value["domain_id"]
    actions += [ExecuteProcess(cmd=argv, name=name, output="screen")
                for name, argv in plan.commands]
    driven = {}
    for spec, args in plan.nodes:
        if plan.is_driven(spec):
            node = LifecycleNode(package="airbrake_ros", executable=spec.executable,
                                 name=spec.name, namespace=value["namespace"] or "/",
                                 ros_arguments=args, output="screen")
            driven[spec.executable] = node
        else:
            node = Node(package="airbrake_ros", executable=spec.executable, name=spec.name,
                        ros_arguments=args, output="screen")
        actions.append(node)
    if driven:
        actions += _lifecycle_sequence(driven)
    actions.append(LogInfo(msg=f"{what}: " + ", ".join(s.name for s, _ in plan.nodes)
                           + f" in namespace '{value['namespace'] or '/'}'"
                           + f", lifecycle: {plan.lifecycle}"))
    return actions


_TRANSITION_IDS = {"configure": Transition.TRANSITION_CONFIGURE,
                   "activate": Transition.TRANSITION_ACTIVATE}


def _lifecycle_sequence(driven: dict) -> list:
    """Event handlers that feed every driven node's transition events to one sequencer,
    and the configure requests that begin it."""
    sequencer = LifecycleSequencer(list(driven))
    by_action = {id(node): executable for executable, node in driven.items()}

    def emit(requests):
        return [EmitEvent(event=ChangeState(
            lifecycle_node_matcher=matches_action(driven[executable]),
            transition_id=_TRANSITION_IDS[transition])) for executable, transition in requests]

    def on_transition(context):
        event = context.locals.event
        requests = sequencer.on_state(by_action[id(event.action)], event.goal_state)
        if sequencer.stopped:
            return [LogInfo(msg=f"lifecycle sequence stopped: {sequencer.stopped}")]
        return emit(requests)

    handlers = [RegisterEventHandler(OnStateTransition(
        target_lifecycle_node=node, entities=[OpaqueFunction(function=on_transition)]))
        for node in driven.values()]
    return handlers + emit(sequencer.start())


def _description(arguments, function):
    return LaunchDescription(
        [DeclareLaunchArgument(name, default_value=default, description=text)
         for name, default, text in arguments] + [OpaqueFunction(function=function)])


def bench_description(bench: str) -> LaunchDescription:
    """The bench (``sim``: plant_sim; ``can``: can_bridge, valve_emulator and the hub)."""
    arguments = BENCH + (CAN if bench == "can" else CLOCK)

    def processes(context):
        value = _values(context, arguments)
        extra = {"can_port": int(value["can_port"])} if bench == "can" else {
            "clock": value["clock"]}
        plan = bench_plan(bench=bench, controller=value["controller"],
                          scenario=value["scenario"], params_file=value["params_file"],
                          namespace=value["namespace"], bag=value["bag"],
                          lifecycle=value["lifecycle"], **extra)
        return _actions(plan, value, f"{bench} bench")
    return _description(arguments, processes)


def identification_description() -> LaunchDescription:
    """One operating point's PRBS experiment (lockstep)."""
    def processes(context):
        value = _values(context, IDENTIFICATION)
        plan = identification_plan(
            point_bar=float(value["point_bar"]),
            prbs_magnitude=float(value["prbs_magnitude"]) if value["prbs_magnitude"] else None,
            params_file=value["params_file"], namespace=value["namespace"], bag=value["bag"],
            lifecycle=value["lifecycle"])
        return _actions(plan, value, "identification")
    return _description(IDENTIFICATION, processes)
