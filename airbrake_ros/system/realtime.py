"""Real-time scheduling of this process on Linux, without ROS: tighter wake-ups and
SCHED_FIFO where the machine allows it (the CAN hub, the valve emulator, the bridge's
receive thread), each reporting rather than raising when it cannot."""

from __future__ import annotations

import os

#: prctl option PR_SET_TIMERSLACK (linux/prctl.h)
_PR_SET_TIMERSLACK = 29


def set_timer_slack_ns(ns: int = 1) -> bool:
    """Lower this thread's timer slack (prctl PR_SET_TIMERSLACK): tighter wake-ups."""
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, int(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def set_realtime_priority(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` for this process (0: leave it); None or why it failed.

    Lowers the timer slack either way."""
    set_timer_slack_ns(1)
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} not available ({exc}); normal scheduling"
    return None


def set_realtime_priority_all_threads(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` for every thread of this process now (the middleware's
    receive threads too, which wake the executor: a real-time executor fed by normal
    threads still waits for them); threads created later inherit it. 0: leave them.
    None, or why it failed (normal scheduling then)."""
    set_timer_slack_ns(1)
    if priority <= 0:
        return None
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
        except ProcessLookupError:
            pass    # a thread that just ended
        except (OSError, AttributeError) as exc:
            return f"SCHED_FIFO {priority} not available ({exc}); normal scheduling"
    return None


#: mlockall flags (sys/mman.h): the pages mapped now and every one mapped later.
_MCL_CURRENT, _MCL_FUTURE = 1, 2
#: The environment variable that asks a node process for SCHED_FIFO and locked memory
#: (``airbrake bench --rt-priority N`` sets it for the loop's nodes).
RT_PRIORITY_ENV = "AIRBRAKE_RT_PRIORITY"


def lock_memory() -> str | None:
    """mlockall of this process's present and future pages (no page fault in the loop);
    None or why it failed."""
    try:
        import ctypes
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            return f"memory not locked ({os.strerror(ctypes.get_errno())})"
    except (OSError, AttributeError) as exc:
        return f"memory not locked ({exc})"
    return None


def from_environment(environ=os.environ) -> str | None:
    """SCHED_FIFO and locked memory as ``AIRBRAKE_RT_PRIORITY`` asks: one line that says
    what was done or what was not permitted, or None when nothing was asked."""
    value = environ.get(RT_PRIORITY_ENV, "").strip()
    if not value or value == "0":
        return None
    try:
        priority = int(value)
    except ValueError:
        return f"realtime: {RT_PRIORITY_ENV}={value!r} is not a priority; normal scheduling"
    if not 1 <= priority <= 99:
        return f"realtime: {RT_PRIORITY_ENV}={priority} outside 1..99; normal scheduling"
    problems = [p for p in (set_realtime_priority(priority), lock_memory()) if p]
    if not problems:
        return f"realtime: SCHED_FIFO {priority}, memory locked"
    return "realtime: " + "; ".join(problems) + " (needs root or CAP_SYS_NICE and " \
        "RLIMIT_MEMLOCK)"
