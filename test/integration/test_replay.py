"""Replay-driven regression: the shipped reference bag (``bags/step_4bar_pid``, a lockstep
bench run of the PID on the 0 -> 4 bar step) replayed into a fresh ``pid_controller``
reproduces every command and status exactly; a changed gain is caught; bad input gives a
clear message. Planning and comparison are also tested without ROS."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from airbrake_ros.bag.reader import open_bag
from airbrake_ros.analysis.replay import ReplayError, build_plan, compare_message
from airbrake_ros.interface import topics
from airbrake_ros.runner.replay import default_params_files

REPO = Path(__file__).resolve().parents[2]
REFERENCE_BAG = REPO / "bags" / "step_4bar_pid"
# names as the bag has them (the bench ran in the root namespace)
CHAMBER, REFERENCE, SUPPLY, STATUS, COMMAND = (topics.resolve(t) for t in (
    topics.CHAMBER_PRESSURE, topics.REFERENCE_PRESSURE, topics.SUPPLY_PRESSURE,
    topics.CONTROLLER_STATUS, topics.VALVE_COMMAND))
INPUTS = [CHAMBER, REFERENCE]
OUTPUTS = [STATUS, COMMAND]


def replay(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "airbrake_ros.cli.bag", "replay", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_reference_bag_is_small_and_complete():
    size = sum(p.stat().st_size for p in REFERENCE_BAG.iterdir())
    assert size < 1_000_000
    with open_bag(REFERENCE_BAG) as bag:
        assert bag.topics[CHAMBER]["count"] == 301
        assert bag.topics[COMMAND]["count"] >= 299


def test_plan_of_the_reference_bag():
    with open_bag(REFERENCE_BAG) as bag:
        plan = build_plan(bag, INPUTS, OUTPUTS, mode="lockstep")
        assert len(plan.steps) == 301
        first = plan.steps[0]
        assert first.stamp_ns == 0 and first.trigger.topic == CHAMBER
        assert [m.topic for m in first.before] == [REFERENCE]
        assert first.expect == tuple(OUTPUTS)
        assert all(len(s.before) == 1 and not s.after for s in plan.steps)
        assert sum(1 for s in plan.steps if s.expect) >= 299
        with pytest.raises(ReplayError, match="trigger"):
            build_plan(bag, [REFERENCE], OUTPUTS, mode="lockstep")
        with pytest.raises(ReplayError, match="no topic"):
            build_plan(bag, INPUTS + ["/nope"], OUTPUTS, mode="lockstep")
        ordered = build_plan(bag, INPUTS, OUTPUTS, mode="ordered")
        assert len(ordered.steps) == 301


@dataclass
class _Inner:
    x: float = 0.0


@dataclass
class _Msg:
    u: float = 0.0
    name: str = ""
    values: list = field(default_factory=list)
    inner: _Inner = field(default_factory=_Inner)
    compute_time_s: float = 0.0
    STATUS_OK: int = 0


def test_field_comparison():
    a = _Msg(u=0.5, name="pid", values=[1.0, float("nan")], inner=_Inner(2.0),
             compute_time_s=1e-4)
    same = _Msg(u=0.5, name="pid", values=[1.0, float("nan")], inner=_Inner(2.0),
                compute_time_s=9.0)
    diffs = compare_message(a, same, ignore=["compute_time_s"])
    assert set(diffs) == {"u", "name", "values", "inner.x"}
    assert all(d[0] == 0.0 for d in diffs.values())
    other = _Msg(u=0.5 + 1e-6, name="mpc", values=[1.0], inner=_Inner(float("nan")))
    diffs = compare_message(a, other, ignore=["compute_time_s"])
    assert diffs["u"][0] == pytest.approx(1e-6)
    assert math.isinf(diffs["name"][0]) and math.isinf(diffs["values[len]"][0])
    assert math.isinf(diffs["inner.x"][0])


def test_default_params_files():
    assert [Path(f).name for f in default_params_files("pid_controller")] == ["pid.yaml"]
    assert default_params_files("no_such_node") == []


def test_reference_bag_replays_exactly_into_a_fresh_pid_controller(tmp_path, ros_domain_id):
    report_path = tmp_path / "report.json"
    result = replay(str(REFERENCE_BAG), "--nodes", "pid_controller", "--report",
                    str(report_path), "--domain-id", str(ros_domain_id),
                    "--log-dir", str(tmp_path / "logs"))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "PASS" in result.stdout
    report = json.loads(report_path.read_text())
    assert report["mode"] == "lockstep" and report["passed"]
    # the supply too: a controller refuses references above the envelope, which is
    # relative to the supply pressure (doc/safety.md); and the valve's owner, which a
    # controller follows (only the armed owner's commands are applied)
    assert report["inputs"] == {CHAMBER: "sensor_msgs/msg/FluidPressure",
                                REFERENCE: "sensor_msgs/msg/FluidPressure",
                                SUPPLY: "sensor_msgs/msg/FluidPressure",
                                topics.resolve(topics.VALVE_OWNER):
                                    "airbrake_msgs/msg/ValveOwner"}
    assert set(report["outputs"]) == set(OUTPUTS)
    assert report["max_abs_diff"] <= 1e-9
    fields = {(f["topic"], f["field"]): f for f in report["fields"]}
    u = fields[(COMMAND, "u")]
    assert u["compared"] >= 299 and u["max_abs_diff"] == 0.0
    assert fields[(STATUS, "u_unclamped")]["compared"] >= 299
    assert fields[(STATUS, "status")]["max_abs_diff"] == 0.0
    assert not any(report["missing"].values())


def test_a_changed_gain_is_caught(tmp_path, ros_domain_id):
    params = tmp_path / "pid_changed.yaml"
    base = (REPO / "config" / "pid.yaml").read_text()
    params.write_text(base.replace("feedforward_gain: 0.9925", "feedforward_gain: 1.0000"))
    assert params.read_text() != base
    result = replay(str(REFERENCE_BAG), "--nodes", "pid_controller", "--params-file",
                    str(params), "--domain-id", str(ros_domain_id))
    assert result.returncode == 1, result.stdout + result.stderr
    assert "FAIL" in result.stdout and "largest difference" in result.stdout
    worst = [ln for ln in result.stdout.splitlines() if ln.startswith("largest")][0]
    assert float(worst.split()[2].rstrip(";(")) > 1e-4


@pytest.mark.parametrize("args,expect", [
    (["--nodes", "gs_mpc_does_not_exist"], "unknown node executable"),
    (["--nodes", "pid_controller", "--params-file", "/nonexistent.yaml"], "no such file"),
])
def test_bad_replay_arguments(args, expect, ros_domain_id):
    result = replay(str(REFERENCE_BAG), *args)
    assert result.returncode == 1 and expect in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


def test_replay_of_a_broken_bag(tmp_path, ros_domain_id):
    result = replay(str(tmp_path / "nothing"), "--nodes", "pid_controller")
    assert result.returncode == 1 and "does not exist" in result.stderr
    assert "Traceback" not in result.stderr
