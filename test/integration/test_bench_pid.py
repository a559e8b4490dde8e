"""The whole simulated bench over DDS: plant_sim, reference_generator, pid_controller and
mcap_recorder as separate processes in lockstep, on the 0 -> 4 bar step."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from dds_harness import assert_sample_for_sample

from airbrake_ros.core.units import PA_PER_BAR
from airbrake_ros.interface import topics


def airbrake(*args, timeout=240):
    exe = Path(sys.executable).parent / "airbrake"
    return subprocess.run([str(exe), *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def step_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_pid")
    domain = 20 + (os.getpid() * 7 + 40) % 81
    result = airbrake("bench", "--scenario", "step_4bar", "--controller", "pid",
                      "--out", str(out), "--domain-id", str(domain))
    assert result.returncode == 0, result.stdout + result.stderr
    return out, result


def test_pid_tracks_the_4_bar_step(step_run):
    out, _ = step_run
    metrics = json.loads((out / "metrics.json").read_text())
    charge, release = metrics["steps"]
    assert charge["direction"] == "charge" and release["direction"] == "discharge"
    assert charge["target_bar"] == pytest.approx(4.0)
    # the tuned PID (doc/pid_tuning.md): no overshoot to speak of, on target, and a
    # rise time well within FMVSS 121's 0.45 s (the twin gives 0.198 s, 1.2 %)
    assert charge["rise_time_s"] < 0.6
    assert charge["overshoot_percent"] < 3.0
    assert abs(charge["steady_state_error_bar"]) < 0.03
    assert charge["settling_time_s"] is not None and charge["settling_time_s"] < 1.2
    assert release["rise_time_s"] < 1.0
    assert abs(release["steady_state_error_bar"]) < 0.03
    # no controller beats the fully open valve; the bound of the release starts from a
    # chamber at wall temperature, while the chamber released here is still warm from its
    # charge and vents faster: the fully open exhaust after this charge and a 1.5 s hold
    # takes 0.208 s where the bound from the same pressure says 0.225 s (0.92 x), and the
    # tuned PID releases at the fully open exhaust
    assert charge["rise_time_s"] >= 0.95 * charge["physical_bound_rise_time_s"]
    assert release["rise_time_s"] >= 0.9 * release["physical_bound_rise_time_s"]
    assert (out / "plot.png").stat().st_size > 10_000


def test_bag_reads_back_with_rosbags_and_is_complete(step_run):
    from rosbags.highlevel import AnyReader

    out, _ = step_run
    with AnyReader([out / "bag"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for topic in (topics.CHAMBER_PRESSURE, topics.REFERENCE_PRESSURE,
                      topics.VALVE_COMMAND, topics.CONTROLLER_STATUS,
                      topics.VALVE_STATE, topics.CLOCK):
            assert counts.get(topics.resolve(topic), 0) > 0, (topic, counts)
        conns = [c for c in reader.connections
                 if c.topic == topics.resolve(topics.VALVE_COMMAND)]
        sequences, stamps = [], []
        for conn, _t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            sequences.append(msg.sequence)
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    # lockstep: one command per 10 ms sample for the whole 3 s scenario, none missing;
    # a command repeated is the answer to a re-published sample (a loaded machine made
    # plant_sim wait too long), the same message again
    from airbrake_ros.bag.sequence_gaps import count_sequence_gaps
    gaps = count_sequence_gaps(("pid", s) for s in sequences)
    assert sequences[0] == 1 and gaps.missing == 0 and not gaps.restarts_by_sender
    repeats = [i for i in range(1, len(sequences)) if sequences[i] == sequences[i - 1]]
    assert all(stamps[i] == stamps[i - 1] for i in repeats)
    assert len(set(round(s, 6) for s in stamps)) >= 300


def test_every_process_was_stopped(step_run):
    out, _ = step_run
    manifest = json.loads((out / "logs" / "processes.json").read_text())
    names = {p["name"] for p in manifest}
    assert names == {"plant_sim", "pid_controller", "reference_generator", "mcap_recorder"}
    for p in manifest:
        assert p["exit_code"] == 0, p
        assert not Path(f"/proc/{p['pid']}").exists() or \
            Path(f"/proc/{p['pid']}/status").read_text().find("State:\tZ") >= 0


def test_lockstep_over_dds_reproduces_the_offline_loop_exactly(step_run):
    """Lockstep is deterministic: the same samples as the ROS-free closed loop."""

    from airbrake_ros.analysis import record as experiment
    from airbrake_ros.core.closed_loop import simulate
    from airbrake_ros.core.control.pid import PidController, PidParameters
    from airbrake_ros.core.parameters import load
    from airbrake_ros.core.plant import PlantParameters
    from airbrake_ros.core.reference import ReferenceProfile, ScenarioParameters
    from airbrake_ros.system.config import config_dir

    out, _ = step_run
    files = [config_dir() / "plant.yaml", config_dir() / "pid.yaml",
             config_dir() / "scenarios" / "step_4bar.yaml"]
    plant = load(PlantParameters, files, "plant_sim")
    pid = PidController(load(PidParameters, files, "pid_controller"))
    profile = ReferenceProfile.from_parameters(
        load(ScenarioParameters, files, "reference_generator"))
    offline = simulate(plant, lambda t, r, y: pid.make_step(y / PA_PER_BAR, r / PA_PER_BAR),
                       profile, profile.duration_s)
    record = experiment.load_record(out / "bag", plant.atmospheric_pressure_pa)
    assert_sample_for_sample(record, offline)


def test_params_file_overrides_the_supply_pressure(tmp_path):
    override = tmp_path / "supply7.yaml"
    override.write_text("plant_sim:\n  ros__parameters:\n    supply_pressure_gauge_pa: 7.0e5\n")
    out = tmp_path / "run"
    domain = 20 + (os.getpid() * 7 + 41) % 81
    result = airbrake("bench", "--scenario", "step_4bar", "--out", str(out),
                      "--params-file", str(override), "--domain-id", str(domain))
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["supply_pressure_gauge_bar"] == pytest.approx(7.0)
    from rosbags.highlevel import AnyReader
    with AnyReader([out / "bag"]) as reader:
        conns = [c for c in reader.connections
                 if c.topic == topics.resolve(topics.SUPPLY_PRESSURE)]
        _, _, raw = next(reader.messages(connections=conns))
        supply = reader.deserialize(raw, conns[0].msgtype).fluid_pressure
    assert supply == pytest.approx(7.0e5 + 101325.0)


def _samples_seen(domain: int, topic: str, count: int, timeout_s: float) -> int:
    """Messages of ``topic`` received in ``domain`` until ``count`` or the timeout."""
    import time

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import FluidPressure

    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        node = rclpy.create_node("ctrl_c_probe", context=context)
        seen = []
        node.create_subscription(FluidPressure, topic, seen.append, 100)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + timeout_s
        while len(seen) < count and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        node.destroy_node()
        return len(seen)
    finally:
        rclpy.shutdown(context=context)


def test_ctrl_c_stops_every_node(tmp_path):
    import signal
    import time

    domain = 20 + (os.getpid() * 7 + 42) % 81
    exe = Path(sys.executable).parent / "airbrake"
    # a long hold: lockstep runs as fast as the machine, and a scenario of seconds can
    # be over before this test has discovered the bench and sent its SIGINT
    long_hold = tmp_path / "long_hold.yaml"
    long_hold.write_text("reference_generator:\n  ros__parameters:\n"
                         "    segment_kinds: [hold, hold]\n"
                         "    segment_values_gauge_bar: [0.0, 2.0]\n"
                         "    segment_durations_s: [0.3, 600.0]\n")
    out = tmp_path / "run"
    # SIGINT as a terminal's Ctrl-C delivers it: a test run started in the background of
    # a non-interactive shell inherits SIGINT ignored, and so would the bench
    proc = subprocess.Popen([str(exe), "bench", "--scenario", "complex_profile",
                             "--params-file", str(long_hold), "--out", str(out),
                             "--domain-id", str(domain)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        for line in proc.stdout:  # wait until the experiment runs, then interrupt it
            if "running" in line or time.monotonic() > deadline:
                break
        # interrupt once the loop has visibly run (not after a fixed sleep: on a loaded
        # machine a lockstep period can take longer than any sleep chosen here)
        assert _samples_seen(domain, topics.CHAMBER_PRESSURE, 20, timeout_s=60) >= 20
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:      # a failed test leaves no bench running
            proc.kill()
            proc.wait()
    manifest = json.loads((out / "logs" / "processes.json").read_text())
    assert len(manifest) == 4
    for p in manifest:
        assert p["exit_code"] is not None
        assert not Path(f"/proc/{p['pid']}").exists() or \
            "State:\tZ" in Path(f"/proc/{p['pid']}/status").read_text()
    # what was recorded up to the interruption is a closed, readable bag
    from airbrake_ros.bag.reader import bag_summary
    assert bag_summary(out / "bag")["counts"][topics.resolve(topics.CHAMBER_PRESSURE)] > 10


def test_realtime_mode_runs_the_same_experiment(tmp_path):
    """Wall-clock timers instead of lockstep: same scenario, metrics close to lockstep."""
    domain = 20 + (os.getpid() * 7 + 43) % 81
    result = airbrake("bench", "--scenario", "step_4bar", "--clock", "realtime",
                      "--out", str(tmp_path), "--domain-id", str(domain))
    assert result.returncode == 0, result.stdout + result.stderr
    charge, release = json.loads((tmp_path / "metrics.json").read_text())["steps"][:2]
    assert charge["direction"] == "charge" and charge["target_bar"] == pytest.approx(4.0)
    # timing jitter of a 2-core VM: loose bounds (lockstep gives 0.20 s and 1.2 %)
    assert charge["rise_time_s"] < 0.6
    assert charge["overshoot_percent"] < 10.0
    assert abs(charge["steady_state_error_bar"]) < 0.05
    assert release["direction"] == "discharge"
