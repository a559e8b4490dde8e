"""The CAN path as the loop sees it, an option of the one offline simulator (issue 11,
section 4): latency draws with the measured median and 99th percentile, the command
applied that many 1 ms steps late, the pressure frames' resolution, the reference's
phase."""

import numpy as np
import pytest

from airbrake_ros.analysis import comparison, suite
from airbrake_ros.core.can.path_model import CanPathModel
from airbrake_ros.core.parameters import ParameterError, build, load
from airbrake_ros.core.plant import PlantParameters
from airbrake_ros.system import config as config_files


@pytest.fixture(scope="module")
def plant():
    return load(PlantParameters, [config_files.path("plant.yaml")], "plant_sim")


def test_the_draws_have_the_measured_median_and_99th_percentile():
    model = CanPathModel()
    draws = np.array(model.latencies_s(200_000))
    assert np.median(draws) == pytest.approx(model.median_latency_s, rel=0.01)
    assert np.percentile(draws, 99) == pytest.approx(model.p99_latency_s, rel=0.03)
    assert draws.min() > 0.0


def test_a_command_is_applied_whole_integration_steps_late_and_reproducibly():
    model = build(CanPathModel, {"median_latency_s": 0.0031, "p99_latency_s": 0.0031})
    delay = model.delay_steps(10, 0.001)
    assert [delay(k) for k in (0, 5, 9, 500)] == [3, 3, 3, 3]   # floor(3.1 ms / 1 ms)
    jittered = CanPathModel().delay_steps(1000, 0.001)
    again = CanPathModel().delay_steps(1000, 0.001)
    assert [jittered(k) for k in range(1000)] == [again(k) for k in range(1000)]
    assert len({jittered(k) for k in range(1000)}) >= 3


def test_the_reference_lag_is_within_one_period_or_none():
    for seed in range(20):
        lag = build(CanPathModel, {"seed": seed}).reference_lag_s(0.01)
        assert 0.0 <= lag < 0.01
    assert build(CanPathModel, {"reference_phase": False}).reference_lag_s(0.01) == 0.0


def test_a_p99_below_the_median_is_refused():
    with pytest.raises(ParameterError, match="p99_latency_s"):
        build(CanPathModel, {"median_latency_s": 0.004, "p99_latency_s": 0.002})


def test_the_latency_slows_the_pid_loop_and_zero_latency_is_the_lockstep_loop(plant):
    lockstep, rows = comparison.offline_run("pid", "step_4bar", plant)
    none = build(CanPathModel, {"median_latency_s": 0.0, "p99_latency_s": 0.0,
                                "pressure_resolution_pa": 0.0, "reference_phase": False})
    # the same PID: its own file over the CAN bench's controller file (which would give it
    # the CAN loop's hold settle time, comparison.can_controller_files)
    same, _ = comparison.offline_run("pid:pid.yaml", "step_4bar", plant, can_path=none)
    np.testing.assert_array_equal(same.u, lockstep.u)
    late = build(CanPathModel, {"median_latency_s": 0.008, "p99_latency_s": 0.009})
    delayed, delayed_rows = comparison.offline_run("pid", "step_4bar", plant, can_path=late)
    charge, delayed_charge = rows[0], delayed_rows[0]
    assert delayed_charge.rise_time_s >= charge.rise_time_s
    assert not np.array_equal(delayed.u, lockstep.u)


def test_a_suite_on_the_twin_of_the_can_loop_says_so(tmp_path, plant):
    path = tmp_path / "one.yaml"
    path.write_text("airbrake_suite:\n  ros__parameters:\n    description: one\n"
                    "    scenarios: [step_4bar]\n")
    board = suite.run_suite(str(path), ("pid",), plant=plant, can_path=CanPathModel())
    assert board.bench == suite.TWIN_CAN
    assert "CAN path" in suite.markdown(board)
