"""Valve commands missing from a bag, counted by their senders' sequence numbers
(issue 12: "every lost message is counted and reported", including those of a respawned
controller that the recorder had not matched yet)."""

from __future__ import annotations

import pytest
from airbrake_msgs.msg import ValveCommand
from rclpy.serialization import serialize_message

from airbrake_ros.bag.sequence_gaps import command_gaps, count_sequence_gaps
from airbrake_ros.bag.writer import BagWriter
from airbrake_ros.runner.session import BenchError, check_recording


def test_a_contiguous_run_misses_nothing_whatever_it_starts_at():
    gaps = count_sequence_gaps(("pid", s) for s in range(40, 140))
    assert gaps.missing == 0
    assert gaps.received_by_sender == {"pid": 100}


def test_holes_in_a_run_are_counted_per_sender():
    pairs = [("pid", 1), ("pid", 2), ("pid", 5), ("gs_mpc", 7), ("pid", 6), ("gs_mpc", 10)]
    gaps = count_sequence_gaps(pairs)
    assert gaps.missing_by_sender == {"pid": 2, "gs_mpc": 2}
    assert gaps.missing == 4


def test_a_republished_command_is_not_a_gap_nor_a_restart():
    gaps = count_sequence_gaps([("pid", 1), ("pid", 2), ("pid", 2), ("pid", 2), ("pid", 3)])
    assert gaps.missing == 0
    assert gaps.restarts_by_sender == {}


def test_a_restarted_sender_misses_what_it_sent_before_the_recorder_saw_it():
    # the controller was killed after 500 and respawned; its first 73 commands went out
    # before the recorder had matched the new writer
    pairs = [("pid", s) for s in range(1, 501)] + [("pid", s) for s in range(74, 200)]
    gaps = count_sequence_gaps(pairs)
    assert gaps.missing == 73
    assert gaps.restarts_by_sender == {"pid": 1}
    assert gaps.describe() == "pid 73 (1 restart)"


def _bag_with_commands(directory, runs):
    with BagWriter(directory) as writer:
        writer.add_topic("/brake/valve_command", "airbrake_msgs/msg/ValveCommand")
        t_ns = 1_000_000_000
        for sender, sequences in runs:
            for sequence in sequences:
                message = ValveCommand(sequence=sequence, u=0.1, controller=sender)
                writer.write("/brake/valve_command", serialize_message(message), t_ns)
                t_ns += 10_000_000


def test_the_gaps_of_a_recorded_bag_are_found_and_the_experiment_refused(tmp_path):
    bag = tmp_path / "bag"
    _bag_with_commands(bag, [("pid", range(3, 300)), ("pid", range(20, 60))])
    gaps = command_gaps(bag)
    assert gaps.missing == 19
    with pytest.raises(BenchError, match="missing 19 valve commands.*pid 19"):
        check_recording(bag)


def test_a_complete_bag_is_accepted(tmp_path):
    bag = tmp_path / "bag"
    _bag_with_commands(bag, [("pid", range(1, 300)), ("prbs", range(5, 50))])
    assert command_gaps(bag).missing == 0
    check_recording(bag)
