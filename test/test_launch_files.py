"""The launch files, with the real launch system: one launch_testing test per launch file.

Each ``test/launch/check_*.py`` is a launch_testing file, run with the ``launch_test``
command of ../shared/ros2-tools (its pytest plugin does not load under pytest 9): it
brings the launch file up in a namespace of its own, checks that the loop tracks, and
has launch end it with SIGINT; its post-shutdown test checks every exit code. Here,
after ``launch_test`` returned, no process of it may be left: every process it started
carries a marker in its environment, and /proc is searched for it.
"""
import os
import shutil
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
LAUNCH_TEST = Path(sys.prefix) / "bin" / "launch_test"
CHECKS = {"check_sim_bench.py": 144, "check_can_bench.py": 145,
          "check_identification.py": 146, "check_sim_bench_lifecycle.py": 147}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def processes_with(marker: str) -> list[str]:
    """Command lines of the live processes whose environment holds ``marker``."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if marker.encode() in (proc / "environ").read_bytes():
                cmdline = (proc / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                state = next(line for line in (proc / "status").read_text().splitlines()
                             if line.startswith("State:"))
                if "zombie" not in state:
                    found.append(f"{proc.name}: {cmdline}")
        except OSError:
            continue   # ended meanwhile, or not ours to read
    return found


@pytest.mark.parametrize("check", sorted(CHECKS))
def test_launch_file_tracks_and_stops_cleanly(check, tmp_path):
    if not LAUNCH_TEST.exists():
        pytest.skip("launch_testing is not installed (make env installs it from "
                    "../shared/ros2-tools when that folder is there)")
    marker = f"AIRBRAKE_LAUNCH_MARKER={uuid.uuid4().hex}"
    env = dict(os.environ, ROS_DOMAIN_ID=str(CHECKS[check]),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               AMENT_PREFIX_PATH=os.pathsep.join(
                   [sys.prefix] + [p for p in os.environ.get("AMENT_PREFIX_PATH", "")
                                   .split(os.pathsep) if p and p != sys.prefix]),
               AIRBRAKE_LAUNCH_NAMESPACE=f"/launch_{Path(check).stem}_{os.getpid()}",
               AIRBRAKE_LAUNCH_CAN_PORT=str(free_port()),
               ROS_LOG_DIR=str(tmp_path / "ros_log"))
    env["AIRBRAKE_LAUNCH_MARKER"] = marker.split("=", 1)[1]
    proc = subprocess.run([str(LAUNCH_TEST), str(HERE / "launch" / check)], env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-6000:]
    assert "FAILED" not in proc.stdout, proc.stdout[-6000:]
    deadline = time.monotonic() + 5.0
    while processes_with(marker) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert processes_with(marker) == [], "orphans of " + check
    shutil.rmtree(tmp_path / "ros_log", ignore_errors=True)
