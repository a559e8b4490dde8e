"""Runtime parameters, set with the real ``ros2 param`` while the nodes run.

The tuning knobs change (validated in the on-set callback, applied in the post-set
callback, the node says so in its log): the valve side's safe state, the PID gains, the
reference scaling, the pilot-relay MPC's weights, the filter's covariances. What a node
reads at start is refused with a reason that says how to set it (restart with ``-p``),
a value out of range is refused with the range, and ``use_sim_time`` cannot be flipped
under the running realtime plant.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from airbrake_ros.system import config as config_files

VENV = Path(sys.prefix)
ROS2 = VENV / "bin" / "ros2"
DOMAIN_ID = "149"
NODES = {
    "plant_sim": ["plant.yaml"],
    "pid_controller": ["plant.yaml", "pid.yaml"],
    "reference_generator": ["plant.yaml", "scenarios/paper_steps.yaml"],
    "kalman_estimator": ["plant.yaml", "gs_mpc.yaml"],
    "gs_mpc": ["plant.yaml", "gs_mpc.yaml"],
}
# (node, parameter, value, accepted, what the answer or the node's log must say)
CHANGES = [
    ("plant_sim", "safe_state", "vent", True, "valve driver: safe state vent"),
    ("plant_sim", "supply_pressure_gauge_pa", "600000.0", False,
     "restart it with --ros-args -p supply_pressure_gauge_pa:=<value>"),
    ("plant_sim", "use_sim_time", "true", False, "use_sim_time cannot change while "
     "plant_sim runs"),
    ("pid_controller", "kp_per_bar", "1.25", True, "PID gains changed"),
    ("pid_controller", "ki_per_bar_s", "-1.0", False, "failed"),   # out of range
    ("reference_generator", "scale", "0.5", True, "reference scale 0.5"),
    ("gs_mpc", "terminal_weight", "2.0", True, "MPC tuning changed"),
    ("gs_mpc", "horizon_samples", "10", False, "restart it with --ros-args -p "
     "horizon_samples:=<value>"),
    ("kalman_estimator", "measurement_noise_bar2", "0.0001", True,
     "filter tuning changed"),
]


def test_tuning_knobs_change_and_the_rest_is_refused_with_a_reason(tmp_path):
    if not ROS2.exists():
        pytest.skip("the ros2 CLI is not installed (make env installs it from "
                    "../shared/ros2-tools when that folder is there)")
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(
        [sys.prefix] + [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                        if p and p != sys.prefix])
    procs, logs = {}, {}
    try:
        for node, files in NODES.items():
            logs[node] = tmp_path / f"{node}.log"
            args = [a for f in files for a in ("--params-file", str(config_files.path(f)))]
            with open(logs[node], "wb") as log:
                procs[node] = subprocess.Popen(
                    [str(VENV / "bin" / node), "--ros-args", *args], env=env, stdout=log,
                    stderr=subprocess.STDOUT, start_new_session=True)
        # one `ros2 param load` per node (each sets its parameters one by one and prints
        # every answer), the nodes' loads side by side: each call waits for its own
        # discovery, and they wait together instead of one after the other
        loads = []
        for node in NODES:
            mine = [(name, value) for n, name, value, _, _ in CHANGES if n == node]
            if not mine:
                continue
            path = tmp_path / f"set_{node}.yaml"
            path.write_text(f"/{node}:\n  ros__parameters:\n" + "".join(
                f"    {name}: {value}\n" for name, value in mine))
            loads.append(subprocess.Popen(
                [str(ROS2), "param", "load", "--no-daemon", "--timeout", "30", f"/{node}",
                 str(path)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                text=True))
        out = "".join(proc.communicate(timeout=300)[0] for proc in loads)
        out += subprocess.run(
            [str(ROS2), "param", "get", "--no-daemon", "--timeout", "30", "/plant_sim",
             "safe_state"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, timeout=300).stdout
        time.sleep(0.5)   # the nodes' logs of what they applied
        for node, name, value, accepted, said in CHANGES:
            answer = next((a for a in out.splitlines()
                           if a.startswith(f"Set parameter {name} ")), "")
            assert answer, (node, name, out)
            assert ("successful" in answer) == accepted, (node, name, answer)
            text = answer if not accepted else logs[node].read_text(errors="replace")
            assert said in text, (node, name, answer, text[-2000:])
        assert "String value is: vent" in out, out
        for node, proc in procs.items():
            assert proc.poll() is None, (node, logs[node].read_text(errors="replace"))
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for proc in procs.values():
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
