"""The ``--ros-args`` command line, read by a process that has no rclpy to read it.

The bench gives every process it starts a node's command line: ``--ros-args
--params-file F ... -p name:=value [--]``. ``valve_emulator`` (a CAN device, not on DDS)
takes its parameters from that line, and ``can_bridge`` needs one of its parameters
before ``rclpy.init`` (its DDS transport). The files are read by
:func:`airbrake_ros.core.parameters.read_params_files`, the reader of every offline tool;
a ``-p`` value is YAML, as rcl parses it; later files and then the overrides win.
"""

from __future__ import annotations

import os

from airbrake_ros.core.parameters import ParameterError, read_params_files, yaml_load_ros

#: Options of a ROS command line that take a value: accepted and ignored (no ROS here).
_OPTIONS_WITH_VALUE = {"-r", "--remap", "--log-level", "-e", "--enclave",
                       "--log-config-file"}
#: Flags of a ROS command line: accepted and ignored.
_FLAGS = {"--disable-stdout-logs", "--disable-rosout-logs", "--enable-stdout-logs",
          "--enable-rosout-logs", "--disable-external-lib-logs"}
#: Parameters (name prefixes) rclpy gives every node, which a process without it ignores.
ROS_NODE_PARAMETERS = ("use_sim_time", "qos_overrides.", "start_type_description_service")


def ros_args_tokens(argv: list[str]) -> list[str]:
    """The tokens of every ``--ros-args ... [--]`` block of a command line."""
    out, inside = [], False
    for a in argv:
        if a == "--ros-args":
            inside = True
        elif a == "--":
            inside = False
        elif inside:
            out.append(a)
    return out


def parse_ros_args(argv: list[str]) -> tuple[list[str], dict]:
    """``--params-file`` files and ``-p name:=value`` overrides of a node command line.

    Accepts the ``--ros-args ... [--]`` form the bench uses (and plain ``--params-file``);
    remappings, log levels and enclaves are accepted and ignored. Anything else raises
    :class:`~airbrake_ros.core.parameters.ParameterError`.
    """
    files: list[str] = []
    overrides: dict = {}
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in ("--ros-args", "--") or a in _FLAGS:
            i += 1
        elif a == "--params-file":
            if i + 1 >= len(argv):
                raise ParameterError("--params-file", "needs a file name")
            files.append(argv[i + 1])
            i += 2
        elif a in ("-p", "--param"):
            if i + 1 >= len(argv) or ":=" not in argv[i + 1]:
                raise ParameterError(a, "expects name:=value")
            name, text = argv[i + 1].split(":=", 1)
            value = yaml_load_ros(text) if text.strip() else ""
            overrides[name.strip()] = "" if value is None else value
            i += 2
        elif a in _OPTIONS_WITH_VALUE:
            i += 2
        else:
            raise ParameterError(a, "unexpected command-line argument")
    return files, overrides


def node_parameters(argv: list[str], node_name: str) -> tuple[list[str], dict]:
    """(parameter files, values for ``node_name``) of a node command line ``argv``.

    The values are the files' (sections ``node_name`` and ``/**``) updated by the ``-p``
    overrides, without :data:`ROS_NODE_PARAMETERS`. A missing file or a malformed line
    raises :class:`~airbrake_ros.core.parameters.ParameterError`.
    """
    files, overrides = parse_ros_args(argv)
    for f in files:
        if not os.path.isfile(f):
            raise ParameterError("--params-file", f"{f}: no such file")
    values = read_params_files(files, node_name)
    values.update(overrides)
    return files, {k: v for k, v in values.items() if not k.startswith(ROS_NODE_PARAMETERS)}


def namespaced_params_files(files, directory) -> list[str]:
    """Copies of the ROS 2 parameter files ``files`` in ``directory`` whose node keys match
    the node in any namespace (``plant_sim:`` becomes ``/**/plant_sim:``), for a bench
    moved by ``-r __ns:=``: rcl applies a bare node name to the root namespace only.
    Keys that are already absolute or wildcards stay."""
    import yaml

    os.makedirs(directory, exist_ok=True)
    out = []
    for i, path in enumerate(files):
        with open(path, encoding="utf-8") as stream:
            doc = yaml_load_ros(stream) or {}
        moved = {(k if str(k).startswith("/") else "/**/" + str(k)): v
                 for k, v in doc.items()}
        target = os.path.join(directory, f"{i:02d}_{os.path.basename(path)}")
        with open(target, "w", encoding="utf-8") as stream:
            yaml.safe_dump(moved, stream, sort_keys=False)
        out.append(target)
    return out
