"""The fault campaign's count of silent losses (issue 12: "every lost message is counted
and reported"): a message the probe received that the bag does not hold, found by who it
is, so that the probe's and the recorder's clocks of one message cannot make a loss."""

from __future__ import annotations

from airbrake_msgs.msg import ValveCommand
from rclpy.serialization import serialize_message
from sensor_msgs.msg import FluidPressure

from airbrake_ros.bag.writer import BagWriter
from airbrake_ros.interface import topics
from airbrake_ros.runner.faults import _bag_losses

T0_NS = 1_000_000_000_000
PERIOD_NS = 10_000_000


def _record(directory, sequences_in_bag, samples):
    with BagWriter(directory) as writer:
        writer.add_topic("/" + topics.VALVE_COMMAND, "airbrake_msgs/msg/ValveCommand")
        writer.add_topic("/" + topics.CHAMBER_PRESSURE, "sensor_msgs/msg/FluidPressure")
        for k in range(samples):
            t_ns = T0_NS + k * PERIOD_NS
            sample = FluidPressure(fluid_pressure=4.0e5)
            sample.header.stamp.sec, sample.header.stamp.nanosec = divmod(t_ns, 10**9)
            writer.write("/" + topics.CHAMBER_PRESSURE, serialize_message(sample), t_ns)
            if k + 1 in sequences_in_bag:
                command = ValveCommand(sequence=k + 1, u=0.1, controller="pid")
                writer.write("/" + topics.VALVE_COMMAND, serialize_message(command),
                             t_ns + 1_000_000)


def _probe(samples, skew_s=0.0):
    """What the probe saw: every sample and command, by its own (skewed) clock."""
    pressures = [((T0_NS + k * PERIOD_NS) * 1e-9 + skew_s, T0_NS + k * PERIOD_NS)
                 for k in range(samples)]
    commands = [((T0_NS + k * PERIOD_NS + 1_000_000) * 1e-9 + skew_s, ("pid", k + 1))
                for k in range(samples)]
    return {topics.CHAMBER_PRESSURE: pressures, topics.VALVE_COMMAND: commands}


def _row():
    return {"fault": "emergency_stop", "situation": "step"}


def test_clocks_that_differ_at_the_window_edges_lose_nothing(tmp_path):
    _record(tmp_path / "bag", set(range(1, 301)), 300)
    row = _row()
    # the probe got every message 0.3 ms after the recorder: the first command sits
    # inside the window by the probe's clock and outside it by the recorder's
    _bag_losses(tmp_path / "bag", row, _probe(300, skew_s=3e-4), T0_NS * 1e-9 + 0.0012)
    assert row["silent_loss"] == 0
    assert row["commands_missing_by_sequence"] == 0


def test_a_command_the_probe_saw_and_the_bag_lacks_is_a_silent_loss(tmp_path):
    in_bag = set(range(1, 301)) - {150}
    _record(tmp_path / "bag", in_bag, 300)
    row = _row()
    _bag_losses(tmp_path / "bag", row, _probe(300), T0_NS * 1e-9)
    # the sequence gap counts it: counted, so not silent
    assert row["commands_missing_by_sequence"] == 1
    assert row["silent_loss"] == 0
    # another sender's only command: no sequence gap can show its loss
    _record(tmp_path / "bag2", set(range(1, 301)), 300)
    row = _row()
    probe = _probe(300)
    probe[topics.VALVE_COMMAND].append((probe[topics.VALVE_COMMAND][100][0], ("rogue", 1)))
    _bag_losses(tmp_path / "bag2", row, probe, T0_NS * 1e-9)
    assert row["silent_loss"] == 1
    assert row["silent_loss_by_topic"] == {"/" + topics.VALVE_COMMAND: 1}
