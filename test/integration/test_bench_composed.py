"""``airbrake bench --compose``: the loop's nodes in one ``bench_container`` process (one
executor), the recorder in its own; the same experiment, sample for sample (issue 14)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from dds_harness import assert_sample_for_sample


def _run(*args, timeout=240):
    return subprocess.run([sys.executable, *args], capture_output=True, text=True,
                          timeout=timeout)


def test_the_container_knows_the_nodes_the_runner_composes():
    from airbrake_ros.nodes.bench_container import NODE_CLASSES, UsageError, parse
    from airbrake_ros.runner.bench_nodes import COMPOSABLE

    assert set(COMPOSABLE) == set(NODE_CLASSES)
    assert parse(["--node", "plant_sim", "--ros-args", "-p", "a:=1", "--node",
                  "pid_controller"]) == [("plant_sim", ["--ros-args", "-p", "a:=1"]),
                                         ("pid_controller", [])]
    for bad in ([], ["plant_sim"], ["--node", "can_bridge"], ["--node"]):
        with pytest.raises(UsageError):
            parse(bad)


def test_a_bad_parameter_stops_the_container_naming_node_and_parameter(ros_domain_id):
    from airbrake_ros.system.config import config_dir

    scenario = str(config_dir() / "scenarios" / "step_4bar.yaml")
    result = _run("-m", "airbrake_ros.nodes.bench_container",
                  "--node", "reference_generator", "--ros-args", "--params-file", scenario,
                  "--node", "pid_controller", "--ros-args", "-p", "kp_per_bar:=-1.0",
                  timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    assert "pid_controller: " in result.stderr and "kp_per_bar" in result.stderr
    assert "Traceback" not in result.stderr


def test_composed_lockstep_run_equals_the_offline_loop(tmp_path, ros_domain_id):
    from airbrake_ros.analysis import comparison
    from airbrake_ros.analysis import record as experiment
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters
    from airbrake_ros.system.config import config_dir

    exe = Path(sys.executable).parent / "airbrake"
    result = subprocess.run([str(exe), "bench", "--scenario", "step_4bar", "--controller",
                             "pid", "--compose", "--out", str(tmp_path), "--domain-id",
                             str(ros_domain_id)], capture_output=True, text=True,
                            timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    manifest = json.loads((tmp_path / "logs" / "processes.json").read_text())
    assert {p["name"]: p["exit_code"] for p in manifest} == {"mcap_recorder": 0,
                                                              "bench_container": 0}
    assert json.loads((tmp_path / "metrics.json").read_text())["composed"] is True

    # the twin of the same experiment (the shipped PID on the shipped plant)
    plant = load(PlantParameters, [config_dir() / "plant.yaml"], "plant_sim")
    offline, _rows = comparison.offline_run("pid", "step_4bar", plant)
    record = experiment.load_record(tmp_path / "bag", plant.atmospheric_pressure_pa)
    assert_sample_for_sample(record, offline)
