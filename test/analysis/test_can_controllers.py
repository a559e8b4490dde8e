"""The controllers of the CAN bench and of its twin know the loop's command delay; those of
the lockstep bench do not (doc/mpc.md, section 12)."""

from airbrake_ros.analysis import comparison
from airbrake_ros.analysis.twin import offline_controller
from airbrake_ros.core.control.designs import GainScheduleSettings
from airbrake_ros.core.control.pid import PidParameters
from airbrake_ros.core.control.pilot_kalman import PilotKalmanParameters
from airbrake_ros.core.parameters import load
from airbrake_ros.runner.valve_side import BenchSelection
from airbrake_ros.system import config as config_files


def test_the_can_bench_and_its_twin_give_the_controllers_the_same_delay_file():
    can = load(BenchSelection, [config_files.path("bench_can.yaml")], "airbrake_bench")
    sim = load(BenchSelection, [config_files.path("bench_sim.yaml")], "airbrake_bench")
    assert comparison.CAN_CONTROLLERS_FILE in can.params_files
    assert comparison.CAN_CONTROLLERS_FILE not in sim.params_files
    path = config_files.path(comparison.CAN_CONTROLLERS_FILE)
    # both nodes of the GS-MPC predict with the same delay, within one period
    delays = {node: load(GainScheduleSettings, [path], node).command_delay_s
              for node in ("gs_mpc", "kalman_estimator")}
    assert delays["gs_mpc"] == delays["kalman_estimator"]
    assert 0.0 < delays["gs_mpc"] < 0.01
    assert load(PilotKalmanParameters, [path], "kalman_estimator").command_delay_noise_s > 0.0


def test_the_twin_of_the_can_bench_builds_the_delay_aware_controller(tmp_path):
    files = comparison.can_controller_files("gs_mpc", [])
    controller = offline_controller(files)
    assert controller.mpc.command_delay_s == controller.estimator.command_delay_s > 0.0
    # the lockstep twin: no delay (sample for sample the DDS run)
    lockstep = offline_controller()
    assert lockstep.mpc.command_delay_s == lockstep.estimator.command_delay_s == 0.0
    # a controller's own file comes after the CAN file: it may say it knows no delay
    own = tmp_path / "gs_mpc_unaware.yaml"
    own.write_text(config_files.path("gs_mpc.yaml").read_text() + "\n".join([
        "", "    command_delay_s: 0.0", ""]))
    unaware = offline_controller(comparison.can_controller_files("gs_mpc", [own]))
    assert unaware.mpc.command_delay_s == 0.0
    # the CAN file over the node's own default file, as on the CAN bench: the PID keeps
    # its lockstep tuning there (the CAN swap test compares both loops with one PID)
    pid_can = load(PidParameters, comparison.can_controller_files("pid", []), "pid_controller")
    pid_lockstep = load(PidParameters, [config_files.path("pid.yaml")], "pid_controller")
    assert pid_can == pid_lockstep
