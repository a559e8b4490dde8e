"""The order of the managed nodes' transitions (issue 12, section 3), shared by
``airbrake bench`` (runner/session.py) and the launch files (``lifecycle:=launch``):
what a node needs is active before it, and the valve side is the first to leave."""

import pytest

from airbrake_ros.runner.bench_nodes import transition_stages
from airbrake_ros.runner.launch_plan import LifecycleSequencer, bench_plan
from airbrake_ros.runner.session import BenchError

GS_MPC_BENCH = ["mcap_recorder", "plant_sim", "kalman_estimator", "gs_mpc",
                "reference_generator"]


def test_activation_goes_estimator_controller_valve_side():
    assert transition_stages(GS_MPC_BENCH, "activate") == [
        ["kalman_estimator"], ["gs_mpc"], ["plant_sim"]]


def test_deactivation_begins_with_the_valve_side_and_ends_with_the_estimator():
    assert transition_stages(GS_MPC_BENCH, "deactivate") == [
        ["plant_sim"], ["gs_mpc"], ["kalman_estimator"]]


def test_configure_goes_to_every_managed_node_at_once_and_never_to_the_others():
    assert transition_stages(GS_MPC_BENCH, "configure") == [
        ["plant_sim", "kalman_estimator", "gs_mpc"]]
    assert transition_stages(["can_bridge", "pid_controller", "valve_emulator"],
                             "activate") == [["pid_controller"], ["can_bridge"]]


def _reach(sequencer, executable, *states):
    requests = []
    for state in states:
        requests += sequencer.on_state(executable, state)
    return requests


def test_the_launch_sequence_activates_a_stage_only_when_the_one_before_is_active():
    seq = LifecycleSequencer(GS_MPC_BENCH)
    assert sorted(seq.start()) == sorted(
        [(e, "configure") for e in ("plant_sim", "kalman_estimator", "gs_mpc")])
    assert _reach(seq, "gs_mpc", "configuring", "inactive") == []
    assert _reach(seq, "plant_sim", "configuring", "inactive") == []
    # the last one configured: the first stage is due
    assert _reach(seq, "kalman_estimator", "configuring", "inactive") == [
        ("kalman_estimator", "activate")]
    assert _reach(seq, "kalman_estimator", "activating") == []
    assert _reach(seq, "kalman_estimator", "active") == [("gs_mpc", "activate")]
    assert _reach(seq, "gs_mpc", "activating", "active") == [("plant_sim", "activate")]
    assert _reach(seq, "plant_sim", "activating", "active") == []
    assert not seq.stopped


def test_a_request_is_made_once_however_many_events_find_it_due():
    seq = LifecycleSequencer(["plant_sim", "pid_controller"])
    seq.start()
    _reach(seq, "plant_sim", "configuring", "inactive")
    assert _reach(seq, "pid_controller", "configuring", "inactive") == [
        ("pid_controller", "activate")]
    # a repeated event (a second subscriber, a late duplicate) asks nothing again
    assert _reach(seq, "plant_sim", "inactive") == []


def test_a_failed_configure_stops_the_sequence_and_says_who():
    seq = LifecycleSequencer(GS_MPC_BENCH)
    seq.start()
    _reach(seq, "plant_sim", "configuring", "inactive")
    _reach(seq, "gs_mpc", "configuring", "inactive")
    assert _reach(seq, "kalman_estimator", "configuring", "unconfigured") == []
    assert seq.stopped == "kalman_estimator failed to configure"
    assert _reach(seq, "kalman_estimator", "configuring", "inactive") == []


def test_a_launch_plan_in_launch_or_manual_mode_starts_the_managed_nodes_unconfigured():
    for mode, expected in (("autostart", False), ("launch", True), ("manual", True)):
        plan = bench_plan(controller="gs_mpc", scenario="paper_steps", lifecycle=mode)
        for spec, args in plan.nodes:
            unconfigured = "lifecycle_autostart:=false" in args
            managed = spec.executable in ("plant_sim", "kalman_estimator", "gs_mpc")
            assert unconfigured == (expected and managed), (mode, spec.executable)
            assert plan.is_driven(spec) == (mode == "launch" and managed)


def test_an_unknown_lifecycle_mode_is_refused_with_the_known_ones():
    with pytest.raises(BenchError, match="autostart, launch, manual"):
        bench_plan(lifecycle="auto")
