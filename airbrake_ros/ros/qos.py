"""The QoS profiles of the bench's topics, defined once for every node, and DDS's own
liveness watch (:class:`PeerWatch`).

Every sample and command matters (the lockstep bench advances on them), so the bench's
topics are reliable and volatile, 1000 deep: a writer keeps the last 1000 messages for a
reliable reader that has not acknowledged them yet (10 s at the control rate; a recorder
that falls further behind loses messages, and DDS reports them to it as lost), and a
reader's queue holds a burst while its node is busy.

Liveness (issue 12, doc/safety.md section 7): the chamber pressure and the valve command
are periodic (one per 10 ms control period), and their publishers *promise* it with DDS's
deadline and liveliness QoS (:data:`PROMISED_QOS`: a deadline of three control periods,
automatic liveliness with a lease of three control periods). Whoever depends on such a
topic watches it with a :class:`PeerWatch`: a second, message-less subscription that
requests the same deadline and lease, so that DDS itself reports a peer that stopped
publishing (frozen: the deadline) or died (its lease ran out) within three periods.
The data subscriptions keep :data:`CONTROL_QOS`, which requests neither: a publisher
that promises nothing (a test, ``ros2 topic pub``, a bag recorded before) still matches
them; it is only not watched.

The deadline is requested (only a publisher that promises it matches the watch) but
checked here, not taken as DDS's deadline event: taking that event deadlocks the node in
the rmw_fastrtps of Jazzy (its ``take_event`` holds the event's mutex and asks the
DataReader for its status, while Fast DDS's event thread holds the DataReader's mutex and
reports the next missed deadline into the event: an AB-BA lock, caught with gdb in a
composed lockstep bench that then stood still for good; the same fault as
ros2/rmw_fastrtps#890). The EventsExecutor takes an event the instant it is signalled,
which is when the next deadline is most likely to be reported, so there it came within
minutes; the SingleThreadedExecutor's later take only made it rarer (doc/performance.md,
section 7).

The watch's own check is a one-shot deadline per message: a steady timer that every
message restarts, so that it fires its silence (the promised 30 ms; a controller's watch
of the samples :data:`SILENCE_S`, 2.5 periods) after the last message, wherever in the
period the fault came: a silent valve side is reported 15-25 ms after its fault plus the
executor's way, within the three periods. A fixed 10 ms check of a
30 ms age reported it 30-40 ms after the last message, 20-40 ms after the fault (a killed
valve side 30.7-33.7 ms, doc/safety.md section 9.3); a finer fixed check (2.5 ms) would
cost 3.6 % of a core per watch against 0.7 % for the restarts (measured, 100 Hz). The
timer runs on a clock of its own: the EventsExecutor manages timers per clock, and a
restart of a timer of a clock with a due timer queued makes it call that one twice
(doc/performance.md section 7, 2); here the only timer of the clock is the watch's, and
its check looks at the age of the last message, so a call queued before a restart, or
twice, does nothing.
"""

from __future__ import annotations

import time
from typing import Callable

from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

#: Three control periods of 10 ms: what a silent or dead peer may last before it is one.
LIVENESS_PERIOD_S = 0.03
#: The silence a controller's watch of the valve side's samples calls a fault: 2.5
#: control periods (as plant_sim's own command watch, ``command_watch_s``): the last
#: sample came 0-10 ms before the fault, so it is seen 15-25 ms after it, within the
#: three periods. Shorter than the deadline the publishers offer: a requested deadline
#: shorter than the offered one would match nothing, so the watch requests
#: LIVENESS_PERIOD_S and checks this itself. The samples come from the valve side's own
#: timer (SCHED_FIFO in realtime, as the valve's electronics), so they are regular; the
#: commands come from a normally scheduled controller, whose answers are late by more
#: than that on a loaded machine: the valve side's watches of the commands keep the
#: promised LIVENESS_PERIOD_S (25 ms tripped the CAN bridge 1-2 times per 4 s at load
#: 5-6, measured).
SILENCE_S = 0.025
#: A :class:`PeerWatch`'s timer fires this long after the silence it looks for began
#: (the message that restarted it), so that it finds it passed.
DEADLINE_CHECK_MARGIN_S = 0.0005
#: A check later than this after the silence began was held up by this process's load:
#: the watch waits GRACE_S for the node's DDS receive thread before it calls the peer
#: silent (a true silence is reported that much later, only then).
CHECK_LATE_S = 0.002
GRACE_S = 0.002

#: Pressures, references, commands, controller status, estimates.
CONTROL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
#: The publishers of the chamber pressure and the valve command: CONTROL_QOS plus the
#: promise of a message per :data:`LIVENESS_PERIOD_S` and a liveliness lease as long.
PROMISED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE,
                          deadline=Duration(seconds=LIVENESS_PERIOD_S),
                          liveliness=LivelinessPolicy.AUTOMATIC,
                          liveliness_lease_duration=Duration(seconds=LIVENESS_PERIOD_S))
#: A :class:`PeerWatch`'s subscription: requests what PROMISED_QOS offers; best effort and
#: one deep, it only notes that a message came.
WATCH_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE,
                       deadline=Duration(seconds=LIVENESS_PERIOD_S),
                       liveliness=LivelinessPolicy.AUTOMATIC,
                       liveliness_lease_duration=Duration(seconds=LIVENESS_PERIOD_S))


def kept_for_late_joiners(profile: QoSProfile) -> QoSProfile:
    """``profile`` with a transient-local writer: it keeps its last ``depth`` messages for
    a reader that matches it later and asks for them (the recorder, which subscribes
    transient-local where every publisher offers it, as rosbag2 adapts its request to
    the offers: ``bag/qos.subscription_policies_for_offers``). A volatile reader (the
    controllers, the watches) gets only what is published after it matched, as before.
    For a writer that starts while the bench runs (a respawned valve side): its first
    samples went out before the recorder had matched it, and were in no bag and counted
    nowhere (doc/safety.md section 9.3)."""
    kept = QoSProfile(history=profile.history, depth=profile.depth,
                      reliability=profile.reliability,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL,
                      deadline=profile.deadline, liveliness=profile.liveliness,
                      liveliness_lease_duration=profile.liveliness_lease_duration)
    return kept


#: ``/diagnostics``: a status per node and period.
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
#: ``/brake/emergency_stop``, ``/brake/valve_owner``: the last states, also for a node that
#: starts later (a valve side started after an e-stop was pressed stops at once); a few
#: deep, so that a late reader gets the latest state of every writer in order.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: ``/clock``: every tick of the lockstep simulator is a step of every node.
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)
#: A reader of the progress alone (the bench session's ``/clock``): the latest message,
#: best effort, so that it neither holds the writer back nor lags behind a fast loop.
PROGRESS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)


class PeerWatch:
    """The deadline (checked here) and DDS's liveliness events of one topic, as a peer's state.

    ``silent``: ``silence_s`` (the promised deadline, :data:`LIVENESS_PERIOD_S`, unless
    told shorter: :data:`SILENCE_S`) passed without a message since the last one (a
    frozen or overloaded peer) until the next message, checked by a timer that every
    message restarts (see the module docstring: not DDS's deadline event);
    ``deadlines_missed`` counts every ``silence_s`` without a message once;
    ``alive``/``lost``: publishers whose liveliness DDS asserts, and how many leases ran
    out (a killed peer: its process cannot assert any more).
    ``on_change(event)`` is called from the executor at every change ("silent",
    "resumed", "lost", "alive"), and ``changed_at_ns`` is the node clock then.
    Publishers that promise nothing are not matched (``unwatched`` counts them).
    """

    def __init__(self, node: Node, topic: str, msg_type, *,
                 on_change: Callable[[str], None] = lambda event: None,
                 check_deadline: bool = True, silence_s: float = LIVENESS_PERIOD_S):
        self.topic = topic
        self.silence_s = silence_s
        self._node = node
        self._on_change = on_change
        self.silent = False
        self.deadlines_missed = 0
        self.alive = 0
        self.lost = 0
        self.unwatched = 0
        self.taken_late = 0     # messages the check took itself (this node was late)
        self.changed_at_ns = 0
        self._last_message_ns: int | None = None    # monotonic; None: none since start
        self._missed_since_message = 0
        self._checking = False
        callbacks = SubscriptionEventCallbacks(
            liveliness=self._on_liveliness, incompatible_qos=self._on_incompatible,
            use_default_callbacks=False)
        self._subscription = node.create_subscription(
            msg_type, topic, self._on_message, WATCH_QOS, raw=True, event_callbacks=callbacks)
        # a clock of its own: under the EventsExecutor the node's timers are managed per
        # clock, and this one then never shares a dispatch with the node's own timers
        # (its restarts at every message would make a due timer of the node run twice)
        self._deadline_timer = node.create_timer(
            silence_s + DEADLINE_CHECK_MARGIN_S, self._check_deadline,
            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.check_deadline(check_deadline)

    def check_deadline(self, on: bool) -> None:
        """Whether the deadline is checked (realtime); in lockstep a pause of the wall
        clock is no fault, and the timer's wake-ups would only cost the loop CPU (about
        a third more in a composed identification, measured)."""
        self._checking = on
        if on:
            self._deadline_timer.reset()
        else:
            self._deadline_timer.cancel()

    @property
    def fault(self) -> str | None:
        """What is wrong with the peer now, or None."""
        if self.lost and self.alive == 0:
            return f"no publisher of {self.topic} alive ({self.lost} lost)"
        if self.silent:
            return f"nothing on {self.topic} for {self.silence_s * 1e3:.0f} ms"
        return None

    def _changed(self, event: str) -> None:
        self.changed_at_ns = self._node.get_clock().now().nanoseconds
        self._on_change(event)

    def _on_message(self, _data: bytes) -> None:
        self._last_message_ns = time.monotonic_ns()
        self._missed_since_message = 0
        if self._checking:
            # the deadline counts from this message (a reset of a cancelled timer would
            # start it: only while checking)
            self._deadline_timer.reset()
        if self.silent:
            self.silent = False
            self._changed("resumed")

    def _check_deadline(self) -> None:
        """Every silence_s that passed since the last message counts once (as DDS counts
        its ``total_count`` of deadlines); the first makes the peer silent. A call queued
        before a message restarted the timer finds the message younger: nothing."""
        if self._last_message_ns is None:
            return
        missed = int((time.monotonic_ns() - self._last_message_ns)
                     // int(self.silence_s * 1e9))
        if missed <= self._missed_since_message:
            return
        if self._take_waiting() or (not self.silent and self._late_waiting()):
            self.taken_late += 1
            return      # it came: only this node was late to take it (DDS counts arrivals)
        self.deadlines_missed += missed - self._missed_since_message
        self._missed_since_message = missed
        if not self.silent:
            self.silent = True
            self._changed("silent")

    def _late_waiting(self) -> bool:
        """A check that came late (this process starved: the silence found more than
        CHECK_LATE_S after it began) gives the node's DDS receive thread, woken with it,
        GRACE_S to deliver what is in its socket, and takes again: on resuming, the
        executor thread ran the watch before the receive thread had delivered the sample
        it held (fault-free realtime rows: the controller's watch tripped while the
        valve side's stamps were 10 ms apart throughout)."""
        late_ns = time.monotonic_ns() - self._last_message_ns - int(self.silence_s * 1e9)
        if late_ns < int(CHECK_LATE_S * 1e9):
            return False
        time.sleep(GRACE_S)
        return self._take_waiting()

    def _take_waiting(self) -> bool:
        """Whether a message was waiting in the watch's queue (taken now, as the executor
        would): a node that is itself late must not call its peer silent."""
        sub = self._subscription
        with sub.handle:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
        if taken is None:
            return False
        self._on_message(taken[0])
        return True

    def _on_liveliness(self, info) -> None:
        self.alive = info.alive_count
        if info.not_alive_count_change > 0 or info.alive_count_change < 0:
            self.lost += max(info.not_alive_count_change, -info.alive_count_change, 1)
            self._changed("lost")
        elif info.alive_count_change > 0:
            self._changed("alive")

    def _on_incompatible(self, info) -> None:
        self.unwatched = info.total_count

    def values(self) -> dict:
        """Diagnostic key-values of this watch."""
        name = self.topic.rsplit("/", 1)[-1]
        return {f"{name}_publishers_alive": self.alive, f"{name}_publishers_lost": self.lost,
                f"{name}_deadlines_missed": self.deadlines_missed,
                f"{name}_publishers_unwatched": self.unwatched,
                f"{name}_taken_late": self.taken_late}
