"""``bench_container``: several of the package's nodes in one process, on one executor.

The ROS 2 component container for rclpy: the same node classes as the executables,
each with its own ``--ros-args`` (parameter files, ``-p``, remappings), created in the
order given and spun by one executor (:func:`airbrake_ros.ros.executor.run_composed`).
``airbrake bench --compose`` runs the loop's nodes in it for campaigns (issue 14,
doc/performance.md); separate processes stay the default and the reference for timing
claims. Ctrl-C (SIGINT) or SIGTERM stops every node of it::

    bench_container --node plant_sim --ros-args -p clock_mode:=lockstep \\
                    --node pid_controller --ros-args --params-file config/pid.yaml

Only the nodes of :data:`NODE_CLASSES` can be loaded.
"""

from __future__ import annotations

import importlib
import sys

from airbrake_ros.ros.executor import run_composed

#: executable name -> (module, class) of the nodes a container can load.
NODE_CLASSES = {
    "plant_sim": ("airbrake_ros.nodes.plant_sim", "PlantSimNode"),
    "pid_controller": ("airbrake_ros.nodes.pid_controller", "PidControllerNode"),
    "reference_generator": ("airbrake_ros.nodes.reference_generator",
                            "ReferenceGeneratorNode"),
    "kalman_estimator": ("airbrake_ros.nodes.kalman_estimator", "KalmanEstimatorNode"),
    "gs_mpc": ("airbrake_ros.nodes.gs_mpc", "GsMpcNode"),
    "prbs_exciter": ("airbrake_ros.nodes.prbs_exciter", "PrbsExciterNode"),
    "mcap_recorder": ("airbrake_ros.nodes.mcap_recorder", "McapRecorderNode"),
}


USAGE = "bench_container --node NAME [--ros-args ...] [--node NAME [--ros-args ...]] ..."


class UsageError(ValueError):
    pass


def parse(argv: list[str]) -> list[tuple[str, list[str]]]:
    """``--node NAME [--ros-args ...]`` groups: [(NAME, its ROS arguments)]."""
    groups: list[tuple[str, list[str]]] = []
    i = 0
    while i < len(argv):
        if argv[i] != "--node" or i + 1 >= len(argv):
            raise UsageError(f"expected --node NAME, got {' '.join(argv[i:i + 2])!r}")
        name = argv[i + 1]
        if name not in NODE_CLASSES:
            raise UsageError(f"unknown node '{name}'; known: {', '.join(NODE_CLASSES)}")
        j = i + 2
        while j < len(argv) and argv[j] != "--node":
            j += 1
        groups.append((name, argv[i + 2:j]))
        i = j
    if not groups:
        raise UsageError("no --node given")
    return groups


def _factory(name: str, ros_args: list[str]):
    module, cls = NODE_CLASSES[name]
    node_class = getattr(importlib.import_module(module), cls)
    # the node's own arguments only: the container's are nobody's
    return lambda: node_class(cli_args=ros_args, use_global_arguments=False)


def main(args=None) -> int:
    argv = sys.argv[1:] if args is None else list(args)
    try:
        groups = parse(argv)
    except UsageError as exc:
        print(f"bench_container: {exc}\nusage: {USAGE}", file=sys.stderr)
        return 2
    return run_composed([_factory(name, ros_args) for name, ros_args in groups], [],
                        names=[name for name, _ in groups])


if __name__ == "__main__":
    raise SystemExit(main())
