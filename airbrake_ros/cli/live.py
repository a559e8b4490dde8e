"""``airbrake live``: the running bench in Foxglove, or the layout for it.

Starts the ``live_view`` node (the Foxglove WebSocket server on 127.0.0.1, see
:mod:`airbrake_ros.nodes.live_view`) in the bench's domain and namespace, in the place of
this process, so that Ctrl-C stops it as any node; ``--write-layout`` writes the bench's
Foxglove layout for that namespace instead (the root namespace's is shipped).
"""

from __future__ import annotations

import argparse
import os

from airbrake_ros.interface import topics
from airbrake_ros.runner.processes import find_executable
from airbrake_ros.system import config as config_files
from airbrake_ros.system.atomic_file import write_text_atomically
from airbrake_ros.system.live_layout import SHIPPED, layout_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--port", type=int, default=8765,
                        help="TCP port of the WebSocket server on 127.0.0.1 (default 8765)")
    parser.add_argument("--namespace", default="/",
                        help="the bench's namespace (airbrake bench --namespace)")
    parser.add_argument("--domain-id", type=int, default=None,
                        help="the bench's ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID)")
    parser.add_argument("--write-layout", default=None, metavar="FILE.json",
                        help="write the Foxglove layout of the bench in --namespace and "
                             "exit")


def run(args: argparse.Namespace) -> int:
    namespace = topics.normalize_namespace(args.namespace)
    if args.write_layout:
        write_text_atomically(args.write_layout, layout_json(namespace))
        print(f"live: layout {args.write_layout}")
        return 0
    argv = [find_executable("live_view"), "--ros-args", "-p", f"port:={args.port}"]
    if namespace != "/":
        argv += ["-r", f"__ns:={namespace}"]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    layout = config_files.path(str(SHIPPED)) if namespace == "/" else \
        "airbrake live --write-layout FILE.json --namespace " + namespace
    print(f"live: in Foxglove, Open connection -> Foxglove WebSocket -> "
          f"ws://127.0.0.1:{args.port}; layout: {layout}", flush=True)
    os.execve(argv[0], argv, env)
    return 1   # not reached
