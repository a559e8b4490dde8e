"""kalman_estimator and gs_mpc as processes: start-up checks and a closed loop over DDS."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

BIN = Path(sys.executable).parent


@pytest.mark.parametrize("exe,args,name", [
    ("gs_mpc", ["-p", "move_blocks:=[1.0, 2.0]"], "move_blocks"),
    ("gs_mpc", ["-p", "relay_model_path:=/nonexistent.yaml"], "relay_model_path"),
    ("gs_mpc", ["-p", "design:=second_order", "-p", "control_horizons:=[10.0, 70.0, 14.0]"],
     "control_horizons"),
    ("gs_mpc", ["-p", "move_weight:=0.0"], "move_weight"),
    ("gs_mpc", ["-p", "design:=second_order", "-p", "lpv_model_path:=/nonexistent.yaml"],
     "lpv_model_path"),
    ("kalman_estimator", ["-p", "measurement_noise_variance:=-1.0"],
     "measurement_noise_variance"),
    ("kalman_estimator", ["-p", "measurement_noise_bar2:=-1.0"], "measurement_noise_bar2"),
])
def test_bad_design_stops_the_node_naming_the_parameter(ros_domain_id, exe, args, name):
    result = subprocess.run([str(BIN / exe), "--ros-args", *args], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2, result.stderr
    assert name in result.stderr.strip().splitlines()[-1]
    assert "Traceback" not in result.stderr


def test_gs_mpc_closes_the_loop_over_dds(tmp_path):
    domain = int(os.environ.get("ROS_DOMAIN_ID") or 20 + (os.getpid() * 7 + 60) % 81)
    result = subprocess.run(
        [str(BIN / "airbrake"), "bench", "--scenario", "step_4bar", "--controller",
         "gs_mpc", "--out", str(tmp_path), "--domain-id", str(domain)],
        capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    steps = json.loads((tmp_path / "metrics.json").read_text())["steps"]
    charge = next(s for s in steps if s["direction"] == "charge")
    assert charge["target_bar"] == pytest.approx(4.0)
    # the shipped tuning: 1.4 % overshoot, rise 1.27 x the bound (loose bounds here)
    assert charge["rise_time_s"] is not None and charge["rise_time_s"] < 1.6 * charge[
        "physical_bound_rise_time_s"]
    assert charge["overshoot_percent"] < 5.0
    assert abs(charge["steady_state_error_bar"]) < 0.05
    # estimator and MPC in their own processes compute what the ROS-free controller does
    import numpy as np

    from airbrake_ros.analysis import comparison
    from airbrake_ros.system import config as config_files
    from airbrake_ros.analysis import record as experiment
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters
    plant = load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    offline, _rows = comparison.offline_run("gs_mpc", "step_4bar", plant)
    record = experiment.load_record(tmp_path / "bag", plant.atmospheric_pressure_pa)
    n = min(record.t_s.size, offline.t_s.size, record.u.size)
    assert n >= 295
    np.testing.assert_allclose(record.pressure_pa[:n], offline.pressure_pa[:n], atol=1e-6)
    np.testing.assert_allclose(record.u[:n - 1], offline.u[:n - 1], atol=1e-9)
    from rosbags.highlevel import AnyReader
    with AnyReader([tmp_path / "bag"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/brake/controller_status"]
        statuses = [reader.deserialize(raw, conns[0].msgtype)
                    for _c, _t, raw in reader.messages(connections=conns)]
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts.get("/brake/state_estimate", 0) >= 290
    mpc = [s for s in statuses if s.controller == "gs_mpc"]
    assert len(mpc) >= 290
    # the last sample may be answered after the session has deactivated the valve side
    # (the end of the experiment): the safe command, no blend
    waiting = [i for i, s in enumerate(mpc) if s.status == s.STATUS_WAITING]
    assert waiting in ([], [len(mpc) - 1]), waiting
    assert all(abs(sum(s.weights) - 1.0) < 1e-9 for s in mpc[:len(mpc) - len(waiting)])
    assert all(s.compute_time_s < 0.05 for s in mpc)
