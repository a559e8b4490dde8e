"""Messages missing from a bag, counted from their senders' sequence numbers.

DDS reports a message lost only when the recorder's subscription knew the writer when
the message was sent. A writer that appears during a recording (a controller respawned
by the fault campaign, a second controller started by hand) publishes for a while before
the recorder has matched it, and nothing counts those messages. ``ValveCommand.sequence``
does: every sender counts its commands from 1, +1 per command, so a bag's commands show
what never arrived.

Per sender (``ValveCommand.controller``), in log-time order:

* a sequence equal to the previous one is a re-publication (lockstep answers a
  re-published sample with the command it already sent): not a gap;
* a sequence below the previous one is a restart of the sender: its new run starts at 1,
  so the first ``sequence - 1`` commands of that run are missing;
* otherwise ``sequence - previous - 1`` commands are missing.

The first run of every sender is counted from its first recorded command, not from 1:
the bench starts its nodes before the recorder has matched them, and what a controller
sends before the experiment begins (safe commands to a disarmed valve) is no loss.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass, field

from airbrake_ros.interface.topics import VALVE_COMMAND


@dataclass
class SequenceGaps:
    """What a sequence of ``(sender, sequence)`` pairs is missing."""

    missing_by_sender: dict[str, int] = field(default_factory=dict)
    restarts_by_sender: dict[str, int] = field(default_factory=dict)
    received_by_sender: dict[str, int] = field(default_factory=dict)

    @property
    def missing(self) -> int:
        return sum(self.missing_by_sender.values())

    def describe(self) -> str:
        """``pid 73 (1 restart), ...``: the senders with missing messages."""
        parts = []
        for sender, count in sorted(self.missing_by_sender.items()):
            if not count:
                continue
            restarts = self.restarts_by_sender.get(sender, 0)
            parts.append(f"{sender or '(unnamed)'} {count}"
                         + (f" ({restarts} restart{'s' * (restarts != 1)})"
                            if restarts else ""))
        return ", ".join(parts)


def count_sequence_gaps(pairs: Iterable[tuple[str, int]]) -> SequenceGaps:
    """The gaps of ``(sender, sequence)`` pairs in arrival order (rules in the module
    docstring)."""
    gaps = SequenceGaps()
    last: dict[str, int] = {}
    for sender, sequence in pairs:
        sequence = int(sequence)
        gaps.received_by_sender[sender] = gaps.received_by_sender.get(sender, 0) + 1
        gaps.missing_by_sender.setdefault(sender, 0)
        previous = last.get(sender)
        if previous is None:
            pass                                   # first run: counted from here
        elif sequence < previous:
            gaps.restarts_by_sender[sender] = gaps.restarts_by_sender.get(sender, 0) + 1
            gaps.missing_by_sender[sender] += max(0, sequence - 1)
        elif sequence > previous:
            gaps.missing_by_sender[sender] += sequence - previous - 1
        last[sender] = sequence
    return gaps


def command_gaps(bag_dir: str | os.PathLike[str]) -> SequenceGaps:
    """The valve commands a bag is missing, on every ``.../brake/valve_command`` topic it
    recorded (one per bench namespace)."""
    from airbrake_ros.bag.reader import bag_summary, read_messages

    topics = [name for name in bag_summary(bag_dir, allow_empty=True)["topics"]
              if name.endswith("/" + VALVE_COMMAND)]
    if not topics:
        return SequenceGaps()
    return count_sequence_gaps(
        ((f"{topic}:{msg.controller}" if len(topics) > 1 else msg.controller),
         msg.sequence) for topic, _type, _t, msg in read_messages(bag_dir, topics))
