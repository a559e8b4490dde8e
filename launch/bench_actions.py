"""The launch actions of this package's launch files (imported by them; not a launch file).

What to start comes from airbrake_ros.runner.launch_plan, the process set of ``airbrake
bench`` and ``airbrake identify``; here it becomes launch_ros Nodes (package airbrake_ros,
so ``<prefix>/lib/airbrake_ros/<executable>``) and ExecuteProcess actions, every one of
them stopped by Ctrl-C (SIGINT, then SIGTERM and SIGKILL after launch's timeouts).
"""
from launch import LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    ExecuteProcess,
    LogInfo,
    OpaqueFunction,
    SetEnvironmentVariable,
)
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from airbrake_ros.can.bus import SOCKETCAND_DEFAULT_PORT
from airbrake_ros.runner.bench_nodes import CONTROLLERS
from airbrake_ros.runner.launch_plan import bench_plan, identification_plan

COMMON = (
    ("params_file", "", "a ROS 2 parameter file overriding any node's parameters"),
    ("namespace", "", "the bench's namespace: its topics, services and diagnostics"),
    ("domain_id", "", "ROS_DOMAIN_ID of every process (empty: the environment's)"),
    ("bag", "", "record into this directory with mcap_recorder (empty: no recording)"),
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
    actions += [ExecuteProcess(cmd=argv, name=name, output="screen")
                for name, argv in plan.commands]
    actions += [Node(package="airbrake_ros", executable=spec.executable, name=spec.name,
                     ros_arguments=args, output="screen") for spec, args in plan.nodes]
    actions.append(LogInfo(msg=f"{what}: " + ", ".join(s.name for s, _ in plan.nodes)
                           + f" in namespace '{value['namespace'] or '/'}'"))
    return actions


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
                          namespace=value["namespace"], bag=value["bag"], **extra)
        return _actions(plan, value, f"{bench} bench")
    return _description(arguments, processes)


def identification_description() -> LaunchDescription:
    """One operating point's PRBS experiment (lockstep)."""
    def processes(context):
        value = _values(context, IDENTIFICATION)
        plan = identification_plan(
            point_bar=float(value["point_bar"]),
            prbs_magnitude=float(value["prbs_magnitude"]) if value["prbs_magnitude"] else None,
            params_file=value["params_file"], namespace=value["namespace"], bag=value["bag"])
        return _actions(plan, value, "identification")
    return _description(IDENTIFICATION, processes)
