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
