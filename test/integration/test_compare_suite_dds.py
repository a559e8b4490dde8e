"""``airbrake compare --suite`` end to end over DDS (issue 11, section 6): a one-scenario
suite with the PID and the GS-MPC on the lockstep sim bench, every node its own process,
scored like the offline twin's scoreboard and equal to it: the twin is the DDS loop
sample for sample."""

import json
import math

import pytest

from airbrake_ros.analysis.suite import SCORE_COLUMNS
from airbrake_ros.cli.main import main


@pytest.fixture
def one_step_suite(tmp_path):
    path = tmp_path / "one_step.yaml"
    path.write_text("airbrake_suite:\n  ros__parameters:\n    description: one step\n"
                    "    scenarios: [step_4bar]\n")
    return path


def test_the_suite_over_dds_scores_as_the_twin(one_step_suite, tmp_path, ros_domain_id,
                                               capsys):
    dds, twin = tmp_path / "dds", tmp_path / "twin"
    assert main(["compare", "--suite", str(one_step_suite), "--bench", "sim", "--out",
                 str(dds), "--domain-id", str(ros_domain_id)]) == 0
    assert main(["compare", "--suite", str(one_step_suite), "--out", str(twin)]) == 0
    over_dds = json.loads((dds / "scoreboard.json").read_text())
    offline = json.loads((twin / "scoreboard.json").read_text())
    assert over_dds["bench"] == "sim bench over DDS, lockstep"
    assert offline["bench"] == "offline twin"
    for controller in ("pid", "gs_mpc"):
        # the bench's own files of every run, as airbrake bench writes them
        run = dds / "step_4bar" / controller
        assert (run / "bag" / "metadata.yaml").is_file() and (run / "metrics.json").is_file()
        got = over_dds["scenarios"][0]["results"][controller]
        want = offline["scenarios"][0]["results"][controller]
        for key, _header, _format in SCORE_COLUMNS:
            tolerance = 1e-6
            if want[key] is None:
                assert got[key] is None, key
            else:
                assert math.isclose(got[key], want[key], abs_tol=tolerance), (
                    controller, key, got[key], want[key])
    assert over_dds["iae_ratio_geometric_mean"]["gs_mpc"] == pytest.approx(
        offline["iae_ratio_geometric_mean"]["gs_mpc"], abs=1e-6)
    assert "sim bench over DDS, lockstep" in (dds / "scoreboard.md").read_text()
