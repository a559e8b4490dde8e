"""The envelope suite, the scoreboard on the offline twin and the metrics of every run."""

import json
import math

import numpy as np
import pytest

from airbrake_ros.analysis import comparison, suite
from airbrake_ros.analysis import record as experiment
from airbrake_ros.cli.main import main
from airbrake_ros.core.metrics import StepMetrics
from airbrake_ros.core.parameters import load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.core.reference import MODULATED_KINDS, ReferenceProfile, ScenarioParameters
from airbrake_ros.system import config as config_files

BAR = 1e5
SUPPLY_BAR = 5.8


def scenario_values(name):
    return load(ScenarioParameters, [config_files.scenario(name)], "reference_generator")


def test_envelope_holds_the_paper_profiles_and_every_new_scenario():
    names = suite.load_suite("envelope").scenarios
    shipped = {p.stem for p in (config_files.config_dir() / "scenarios").glob("*.yaml")}
    assert names[:2] == ["paper_steps", "complex_profile"]
    assert set(names) == shipped - {"step_4bar"}    # the integration tests' single step
    kinds = {k for n in names for k in scenario_values(n).segment_kinds}
    assert set(MODULATED_KINDS) | {"hold", "ramp"} <= kinds


@pytest.mark.parametrize("name", suite.load_suite("envelope").scenarios[2:])
def test_new_scenarios_are_short_and_within_the_supply(name):
    ref = ReferenceProfile.from_parameters(scenario_values(name))
    assert 5.0 <= ref.duration_s <= 15.0
    values = [ref(k / 100) for k in range(int(ref.duration_s * 100) + 1)]
    assert 0.0 <= min(values) and max(values) <= SUPPLY_BAR * BAR
    assert values[0] == 0.0 and values[-1] == 0.0          # from and back to a vented chamber


def test_unknown_suite_names_the_known_ones():
    with pytest.raises(FileNotFoundError, match="envelope"):
        suite.load_suite("no_such_suite")


@pytest.fixture(scope="module")
def one_step_suite(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "one_step.yaml"
    path.write_text("airbrake_suite:\n  ros__parameters:\n    description: one step\n"
                    "    scenarios: [step_4bar]\n")
    return path


def test_compare_suite_writes_a_finite_scoreboard(one_step_suite, tmp_path, capsys):
    assert main(["compare", "--suite", str(one_step_suite), "--out", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "scoreboard.json").read_text())
    assert doc["controllers"] == ["pid", "gs_mpc"] and doc["baseline"] == "pid"
    (score,) = doc["scenarios"]
    for c in ("pid", "gs_mpc"):
        for key, _header, _fmt in suite.SCORE_COLUMNS:
            value = score["results"][c][key]
            assert value is not None and math.isfinite(value), (c, key)
    for key, _header, _fmt in suite.SCORE_COLUMNS:
        if score["results"]["pid"][key]:          # a ratio to 0 is undefined
            # the ratio of the two values: 0 exactly where the GS-MPC's is 0 (no overshoot)
            ratio = score["ratios"]["gs_mpc"][key]
            assert ratio >= 0.0 and (ratio > 0.0) == bool(score["results"]["gs_mpc"][key]), key
    assert doc["iae_ratio_geometric_mean"]["gs_mpc"] == pytest.approx(
        score["ratios"]["gs_mpc"]["iae_bar_s"])
    md = (tmp_path / "scoreboard.md").read_text()
    assert "| step_4bar | gs_mpc/pid |" in md and "Geometric mean" in md
    assert (tmp_path / "plots" / "step_4bar.png").stat().st_size > 10_000
    assert "scoreboard.md" in capsys.readouterr().out


def test_a_suite_of_scenarios_in_a_folder_plots_each_beside_its_name(tmp_path):
    # the held-out suites name their scenarios by path (holdout/...)
    path = tmp_path / "held_out.yaml"
    path.write_text("airbrake_suite:\n  ros__parameters:\n    description: held out\n"
                    "    scenarios: [holdout/low_pressure_fine]\n")
    board = suite.run_suite(str(path), ("pid",), plot_dir=tmp_path / "plots")
    assert [s.scenario for s in board.scores] == ["holdout/low_pressure_fine"]
    assert (tmp_path / "plots" / "holdout" / "low_pressure_fine.png").stat().st_size > 10_000


def test_compare_suite_on_the_twin_refuses_what_only_a_bench_has(one_step_suite, tmp_path,
                                                                  capsys):
    assert main(["compare", "--suite", str(one_step_suite), "--out", str(tmp_path),
                 "--clock", "realtime"]) == 1
    assert "offline twin" in capsys.readouterr().err and not any(tmp_path.iterdir())


def test_geometric_mean_of_the_iae_ratio():
    board = suite.Scoreboard("s", "", ["pid", "gs_mpc"], 5.8)
    for name, pid_iae, mpc_iae in (("a", 1.0, 0.5), ("b", 1.0, 2.0), ("c", 2.0, 1.0)):
        score = suite.ScenarioScore(name, 1.0)
        for c, iae in (("pid", pid_iae), ("gs_mpc", mpc_iae)):
            score.results[c] = {key: 1.0 for key, _h, _f in suite.SCORE_COLUMNS}
            score.results[c]["iae_bar_s"] = iae
        board.scores.append(score)
    assert board.iae_ratio_geometric_mean("gs_mpc") == pytest.approx(0.5 ** (1 / 3))


def test_metrics_json_has_the_switching_rate_and_the_holds(tmp_path):
    plant = load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")
    loop, rows = comparison.offline_run("pid", "step_4bar", plant)
    rec = experiment.record_from_loop(loop, "pid")
    experiment.write_metrics(tmp_path / "metrics.json", rows, {"scenario": "step_4bar"}, rec)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["scenario"] == "step_4bar" and len(doc["steps"]) == len(rows)
    transitions = sum(int(np.count_nonzero(np.diff(d > 0))) for d in (rec.supply_duty,
                                                                         rec.exhaust_duty))
    assert doc["summary"]["switchings_per_s"] == pytest.approx(
        transitions / (loop.t_s[-1] - loop.t_s[0]))
    assert [h["target_bar"] for h in doc["holds"]] == [0.0, 4.0, 0.0][-len(doc["holds"]):]
    (hold,) = [h for h in doc["holds"] if h["target_bar"] == 4.0]
    assert hold["ripple_bar"] == pytest.approx(doc["summary"]["hold_ripple_bar"])
    assert doc["summary"]["worst_overshoot_percent"] == pytest.approx(
        max(m.overshoot_percent for m in rows))


def test_comparison_markdown_labels_steps_to_a_tenth_of_a_bar():
    def step(start, target):
        return StepMetrics(index=0, direction="discharge", start_time_s=0.0, end_time_s=1.0,
                           start_pressure_bar=start, target_bar=target, rise_time_s=0.1,
                           settling_time_s=0.2, overshoot_percent=0.0, overshoot_bar=0.0,
                           steady_state_error_bar=0.0, iae_bar_s=0.1)
    md = comparison.markdown_side_by_side({"pid": [step(2.5, 1.5)], "gs_mpc": [step(2.5, 1.5)]})
    assert "| 2.5 -> 1.5 bar |" in md


@pytest.mark.parametrize("extra, message", [
    (["--bench", "sim"], "option of the offline twin"),
])
def test_the_can_latency_of_the_twin_is_refused_on_a_bench(one_step_suite, tmp_path, capsys,
                                                           extra, message):
    assert main(["compare", "--suite", str(one_step_suite), "--out", str(tmp_path),
                 "--twin-can-latency", *extra]) == 1
    assert message in capsys.readouterr().err


def test_compare_suite_with_the_can_latency_of_a_parameter_file(one_step_suite, tmp_path):
    model = tmp_path / "path.yaml"
    model.write_text("can_path_model:\n  ros__parameters:\n    median_latency_s: 0.004\n"
                     "    p99_latency_s: 0.006\n")
    assert main(["compare", "--suite", str(one_step_suite), "--controllers", "pid",
                 "--twin-can-latency", str(model), "--out", str(tmp_path / "out")]) == 0
    doc = json.loads((tmp_path / "out" / "scoreboard.json").read_text())
    assert doc["bench"] == suite.TWIN_CAN
    assert main(["compare", "--suite", str(one_step_suite), "--controllers", "pid",
                 "--out", str(tmp_path / "lockstep")]) == 0
    lockstep = json.loads((tmp_path / "lockstep" / "scoreboard.json").read_text())
    assert doc["scenarios"][0]["results"]["pid"]["iae_bar_s"] > \
        lockstep["scenarios"][0]["results"]["pid"]["iae_bar_s"]
