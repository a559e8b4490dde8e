"""Header stamps as integer nanoseconds, and the wall clock for timers.

Stamps are compared and matched as integers (a command answers the sample of the same
stamp), never as floating-point seconds.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType


def to_time_msg(t_ns: int) -> Time:
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def stamp_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def steady_clock() -> Clock:
    """A monotonic wall clock for timers that must run whatever ``use_sim_time`` says."""
    return Clock(clock_type=ClockType.STEADY_TIME)


#: The furthest a lockstep input is published ahead of the sample it belongs to: one
#: control period (at most 1 s, plant_sim's ``control_period_s``).
MAX_LEAD_NS = 1_000_000_000


class StampedInbox:
    """The last messages of one topic by stamp, to give a sample the message of its own
    stamp (issue 14: the reference generator publishes the next period's reference ahead,
    so a controller may hold the references of this sample and of the next one).

    :meth:`for_sample` is the message stamped like the sample; a stream whose stamps are
    off the samples' grid gets, once its newest message is :data:`MAX_LEAD_NS` past the
    sample (its publisher went past the sample's stamp without a message at it), the
    first message stamped at or after the sample, as before the inbox.
    """

    def __init__(self, keep: int = 16):
        self._keep = keep
        self._by_stamp: dict[int, object] = {}
        self.newest = None
        self._newest_ns = -1

    def add(self, msg) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        self._by_stamp[t_ns] = msg
        if t_ns >= self._newest_ns:
            self.newest, self._newest_ns = msg, t_ns
        if len(self._by_stamp) > self._keep:
            del self._by_stamp[min(self._by_stamp)]

    def for_sample(self, t_ns: int):
        """The message for the sample stamped ``t_ns``, or None (not in yet)."""
        msg = self._by_stamp.get(t_ns)
        if msg is not None or self._newest_ns <= t_ns + MAX_LEAD_NS:
            return msg
        return self._by_stamp[min(s for s in self._by_stamp if s >= t_ns)]

    def clear(self) -> None:
        self._by_stamp.clear()
        self.newest, self._newest_ns = None, -1
