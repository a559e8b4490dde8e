"""``airbrake identify`` over DDS and from bags, and the offline twin of the experiment."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from airbrake_ros.analysis import identification as ident
from airbrake_ros.core.ident import qmarkov
from airbrake_ros.core.models.second_order import SecondOrderModel
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.system.config import config_dir
from airbrake_ros.system.lpv_file import load_lpv

SHORT = ["--prbs-order", "5", "--settling-s", "0.5", "--preroll-s", "1.0"]


def airbrake(*args, timeout=300):
    exe = Path(sys.executable).parent / "airbrake"
    return subprocess.run([str(exe), *args], capture_output=True, text=True,
                          timeout=timeout)


def start_airbrake(*args):
    exe = Path(sys.executable).parent / "airbrake"
    return subprocess.Popen([str(exe), *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The composed identification of 2 and 4 bar and, at the same time (the two cores
    are shared, the experiments are not), the 2 bar point with a process per node."""
    out, separate = tmp_path_factory.mktemp("identify"), tmp_path_factory.mktemp("separate")
    domain = 20 + (os.getpid() * 7 + 50) % 81
    procs = [start_airbrake("identify", "--bench", "sim", "--pressures", "2", "4", "--out",
                            str(out), "--domain-id", str(domain), *SHORT),
             start_airbrake("identify", "--bench", "sim", "--pressures", "2", "--out",
                            str(separate), "--domain-id", str((domain + 2 - 1) % 101 + 1),
                            "--separate-processes", *SHORT)]
    finished = []
    try:
        for proc in procs:
            stdout, stderr = proc.communicate(timeout=300)
            finished.append(subprocess.CompletedProcess(proc.args, proc.returncode,
                                                        stdout, stderr))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    return (out, finished[0]), (separate, finished[1])


@pytest.fixture(scope="module")
def identified(runs):
    out, result = runs[0]
    assert result.returncode == 0, result.stdout + result.stderr
    return out, result


def test_identify_writes_model_report_and_bags(identified):
    out, result = identified
    model = load_lpv(out / "lpv_identified.yaml")
    assert [m.operating_point_gauge_bar for m in model.models] == [2.0, 4.0]
    assert all(np.all(np.isfinite(m.theta)) for m in model.models)
    report = (out / "report.md").read_text()
    assert "q-Markov" in report and "ARX" in report and "Table 1" in report
    assert (out / "validation.png").stat().st_size > 10_000
    for point in ("point_2bar", "point_4bar"):
        assert (out / "bags" / point / "metadata.yaml").is_file()


def test_from_bag_reproduces_the_same_models(identified, tmp_path):
    out, _ = identified
    again = airbrake("identify", "--from-bag", str(out / "bags" / "point_2bar"),
                     str(out / "bags" / "point_4bar"), "--out", str(tmp_path))
    assert again.returncode == 0, again.stderr
    first = load_lpv(out / "lpv_identified.yaml")
    second = load_lpv(tmp_path / "lpv_identified.yaml")
    for a, b in zip(first.models, second.models):
        assert a.theta == b.theta


def test_separate_processes_record_the_same_samples_as_composed(identified, runs):
    """The composed experiment (the default: plant_sim and prbs_exciter in one container,
    the clock stopped by plant_sim itself) and one process per node record the same
    samples to the last bit, hence the same model (lockstep is deterministic)."""
    out, _ = identified
    tmp_path, separate = runs[1]
    assert separate.returncode == 0, separate.stdout + separate.stderr
    a = ident.load_point_record(out / "bags" / "point_2bar")
    b = ident.load_point_record(tmp_path / "bags" / "point_2bar")
    for field in ("pressure_gauge_bar", "excitation", "u"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    composed_model = load_lpv(out / "lpv_identified.yaml").models[0]
    assert load_lpv(tmp_path / "lpv_identified.yaml").models[0].theta == composed_model.theta


def test_failed_identification_leaves_the_parameter_file_untouched(tmp_path):
    target = tmp_path / "lpv.yaml"
    target.write_text((config_dir() / "lpv_paper.yaml").read_text())
    before = target.read_bytes()
    not_an_identification_bag = tmp_path / "bag"
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from airbrake_ros.bag.writer import BagWriter
    with BagWriter(not_an_identification_bag) as writer:
        writer.add_topic("/x", "std_msgs/msg/String")
        writer.write("/x", serialize_message(String(data="hello")), 1_000_000)
    result = airbrake("identify", "--from-bag", str(not_an_identification_bag),
                      "--out", str(tmp_path / "out"), "--config-out", str(target))
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    assert "custom_data" in result.stderr and "airbrake identify" in result.stderr
    assert target.read_bytes() == before


def test_offline_twin_identifies_and_flags_saturation():
    """The experiment of prbs_exciter without ROS; the paper's magnitude saturates here."""
    plant = load(PlantParameters, [config_dir() / "plant.yaml"], "plant_sim")
    exp = ident.PointExperiment(3.0, 1.0, 1.0, 2.0, 1, 6, 0.8, 0.12, 0.01,
                                "inverse_repeat", 1)
    record = ident.simulate_point_record(plant, exp)
    assert record.excitation.size == 2 * 63 * 12
    result = ident.identify_point(record)
    assert any("limit" in w for w in result.warnings)
    fit_prbs, fit_steps = ident.validate_point(result.model, plant, exp)
    assert np.isfinite(fit_prbs) and np.isfinite(fit_steps)


def test_short_record_says_what_to_change():
    with pytest.raises(qmarkov.IdentificationError, match="shorter|longer"):
        qmarkov.identify(np.ones(100), np.zeros(100), hold_samples=12, sequence_period=63)


def test_fit_ceiling_is_reached_when_the_plant_is_second_order():
    """On data from a second-order model in the same P loop, the output-error search
    nearly recovers it from a perturbed start (ceiling ~99 %); it never reports less than the
    model's own fit."""
    truth = SecondOrderModel(0.02, 0.11, -1.85, 0.85, sample_time_s=0.01,
                             operating_point_gauge_pa=3e5)
    rng = np.random.default_rng(3)
    e = np.repeat(rng.choice([-0.3, 0.3], size=200), 12)
    steps = np.concatenate([np.full(100, v) for v in (0.0, 0.3, 0.0, -0.3, 0.0)])
    data = ident.ValidationData(
        kp_per_bar=0.3, prbs_excitation=e, preroll=300,
        prbs_measured_bar=ident._linear_closed_loop(truth, 0.3, e, np.zeros(e.size))[300:],
        step_excitation=steps,
        step_measured_bar=ident._linear_closed_loop(truth, 0.3, steps, np.zeros(steps.size)))
    start = SecondOrderModel(0.03, 0.09, -1.80, 0.80, sample_time_s=0.01,
                             operating_point_gauge_pa=3e5)
    fit_start, _ = ident.fit_percent(start, data)
    assert fit_start < 90.0
    assert ident.fit_ceiling_percent(start, data) > 98.0  # local search, dead band kinks
    assert ident.fit_percent(truth, data)[0] == pytest.approx(100.0)


def test_fit_ceiling_bounds_the_q_markov_model_on_the_nonlinear_plant():
    plant = load(PlantParameters, [config_dir() / "plant.yaml"], "plant_sim")
    exp = ident.PointExperiment(3.0, 0.3, 1.0, 2.0, 1, 7, 0.3, 0.12, 0.01,
                                "inverse_repeat", 1)
    result = ident.identify_point(ident.simulate_point_record(plant, exp))
    data = ident.validation_data(plant, exp)
    fit, _ = ident.fit_percent(result.model, data)
    assert fit == pytest.approx(ident.validate_point(result.model, plant, exp)[0])
    assert fit <= ident.fit_ceiling_percent(result.model, data) <= 100.0
