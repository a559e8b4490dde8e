"""``bag_player``: publishes a recorded bag again, with its original timing.

Messages go out in log-time order at the wall time ``start + (log time - first log time)
/ rate``; the payloads are the recorded CDR bytes, unchanged (header stamps included).
Each topic is offered with the QoS its publishers offered when it was recorded
(rosbag2's rule, :func:`airbrake_ros.ros.bag_qos.playback_qos_for_offers`).

Parameters select the topics (``topics``, ``topic_regex``, ``exclude_regex``), rename them
(``remap: ['/from:=/to']``, besides ``--ros-args -r /from:=/to``), choose the part of the
bag (``start_offset_s``, ``duration_s``), the speed (``rate``), repetition (``loop``) and,
with ``publish_clock``, publish ``/clock`` with the bag's time every ``clock_period_s`` of
bag time, so that nodes started with ``use_sim_time:=true`` run on the bag's time (the
recorded ``/clock`` topic, if any, is then not played). ``wait_for_subscribers`` holds the
start until every played topic has that many subscribers, so that nothing is published
before late joiners have matched.

The process ends by itself at the end of the bag (unless ``loop``), after the reliable
subscribers have acknowledged everything (at most ``linger_s``). Exit codes: 0 done (or
interrupted), 1 the bag cannot be played (missing, truncated, empty, a message type not
installed: one line on stderr, no traceback), 2 a bad parameter.
"""

from __future__ import annotations

import re
import sys
import time
from dataclasses import dataclass
from typing import Iterator

import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from airbrake_ros.bag.msgdef import import_message_type
from airbrake_ros.bag.reader import BagReadError, open_bag
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.interface import topics
from airbrake_ros.ros import diagnostics, stamps
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.bag_qos import playback_qos_for_offers
from airbrake_ros.ros.qos import CLOCK_QOS

NS = 1_000_000_000


@dataclass(frozen=True)
class PlayerSettings(ParameterSet):
    bag_path: str = param("", "the bag directory to play (required)")
    rate: float = param(1.0, "playback speed: 2 = twice as fast", low=0.0, low_open=True,
                        high=1000.0)
    loop: bool = param(False, "start again at the end, forever")
    topics: list = param([], "play only these topics (names in the bag); default all",
                         item=str)
    topic_regex: str = param("", "also play every topic matching this regular expression")
    exclude_regex: str = param("", "never play topics matching this")
    remap: list = param([], "topic renamings 'from:=to' (names in the bag)", item=str)
    start_offset_s: float = param(0.0, "start this far (log time) after the bag's first "
                                  "message", low=0.0)
    duration_s: float = param(0.0, "play this much log time; 0 = to the end", low=0.0)
    publish_clock: bool = param(False, "publish /clock with the bag's log time")
    clock_period_s: float = param(0.01, "period of /clock in bag time", low=1e-4,
                                  high=10.0)
    qos_depth: int = param(100, "history depth of each publisher", low=1, high=1_000_000)
    wait_for_subscribers: int = param(0, "before playing, wait until every played topic "
                                      "has this many subscribers", low=0, high=1000)
    wait_timeout_s: float = param(30.0, "give up waiting for subscribers after this long "
                                  "(then play anyway)", low=0.0, high=3600.0)
    delay_s: float = param(0.0, "wall time to wait before playing", low=0.0, high=3600.0)
    linger_s: float = param(2.0, "at the end, wait up to this long for reliable "
                            "subscribers to acknowledge", low=0.0, high=60.0)
    diagnostics_period_s: float = param(1.0, "period of the progress on /diagnostics",
                                        low=0.05, high=60.0)


class PlayError(RuntimeError):
    """The bag cannot be played (a clear one-line reason)."""


def select_topics(available: list[str], settings: PlayerSettings) -> list[str]:
    """The bag topics to play, in the bag's order."""
    try:
        include = re.compile(settings.topic_regex) if settings.topic_regex else None
        exclude = re.compile(settings.exclude_regex) if settings.exclude_regex else None
    except re.error as exc:
        raise ParameterError("topic_regex", f"not a regular expression: {exc}") from None
    unknown = sorted(set(settings.topics) - set(available))
    if unknown:
        raise PlayError(f"the bag has no topic(s) {unknown}; it has {sorted(available)}")
    chosen = []
    for topic in available:
        wanted = (not settings.topics and include is None) or topic in settings.topics or (
            include is not None and include.search(topic) is not None)
        if wanted and not (exclude is not None and exclude.search(topic)):
            chosen.append(topic)
    return chosen


def parse_remap(rules: list[str]) -> dict[str, str]:
    out = {}
    for rule in rules:
        source, sep, target = rule.partition(":=")
        if not sep or not source.startswith("/") or not target.startswith("/"):
            raise ParameterError("remap", f"{rule!r} is not '/from:=/to'")
        out[source] = target
    return out


def clock_ticks(start_ns: int, stop_ns: int | None, period_ns: int) -> Iterator[int]:
    """Bag times of the /clock ticks: start, start + period, ... (before ``stop_ns``)."""
    t = start_ns
    while stop_ns is None or t < stop_ns:
        yield t
        t += period_ns


def merge_clock(messages, ticks: Iterator[int] | None):
    """``(bag_time_ns, message_or_None)`` in time order: each pending clock tick (None)
    comes before the message it precedes or equals; no tick after the last message."""
    next_tick = next(ticks, None) if ticks is not None else None
    for msg in messages:
        while next_tick is not None and next_tick <= msg.log_time_ns:
            yield next_tick, None
            next_tick = next(ticks, None)
        yield msg.log_time_ns, msg


class Player:
    """Publishes the selected topics of an open bag from ``node``, paced by the wall clock."""

    def __init__(self, node: Node, bag, settings: PlayerSettings, remap: dict[str, str]):
        self.node, self.bag, self.s, self.remap = node, bag, settings, remap
        self.log = node.get_logger()
        self.topics = self._topics_to_play()
        self.publishers = {topic: self._publisher(topic) for topic in self.topics}
        self.clock_pub = node.create_publisher(Clock, topics.CLOCK, CLOCK_QOS) \
            if settings.publish_clock else None
        self.diagnostics = diagnostics.Diagnostics(node)
        self.start_ns = bag.start_ns + int(round(settings.start_offset_s * NS))
        self.stop_ns = self.start_ns + int(round(settings.duration_s * NS)) \
            if settings.duration_s > 0 else None
        if self.start_ns > bag.end_ns:
            raise PlayError(f"start_offset_s {settings.start_offset_s} is beyond the bag's "
                            f"end ({(bag.end_ns - bag.start_ns) / NS:.3f} s)")
        self.published = 0
        self.passes = 0

    def _topics_to_play(self) -> list[str]:
        chosen = select_topics(list(self.bag.topics), self.s)
        clock_kept = self.remap.get(topics.CLOCK, topics.CLOCK) == topics.CLOCK
        if self.s.publish_clock and topics.CLOCK in chosen and clock_kept:
            chosen.remove(topics.CLOCK)
            self.log.info("publish_clock: the recorded /clock is not played")
        if not chosen:
            raise PlayError(f"no topic to play (selection matched none of "
                            f"{sorted(self.bag.topics)})")
        return chosen

    def _publisher(self, topic: str):
        type_name = self.bag.topics[topic]["type"]
        try:
            msg_type = import_message_type(type_name)
        except (LookupError, ValueError) as exc:
            raise PlayError(f"cannot play {topic}: {exc} (leave the topic out with "
                            "topics or exclude_regex)") from None
        qos = playback_qos_for_offers(self.bag.topics[topic]["qos"], depth=self.s.qos_depth)
        return self.node.create_publisher(msg_type, self.remap.get(topic, topic), qos)

    def play(self) -> None:
        s = self.s
        self.log.info(f"playing {len(self.topics)} topics of {self.bag.path} from "
                      f"{s.start_offset_s:.3f} s, rate {s.rate}"
                      + (", loop" if s.loop else "") + (", /clock" if self.clock_pub else ""))
        if s.wait_for_subscribers:
            self._wait_for_subscribers()
        if s.delay_s and not _sleep(s.delay_s):
            return
        while rclpy.ok():
            self._play_once()
            if not s.loop:
                break
        if rclpy.ok():
            self._linger()
            self.log.info(f"played {self.published} messages in {self.passes} pass(es)")

    def _wait_for_subscribers(self) -> None:
        wanted = self.s.wait_for_subscribers
        deadline = time.monotonic() + self.s.wait_timeout_s
        while rclpy.ok() and any(p.get_subscription_count() < wanted
                                 for p in self.publishers.values()):
            if time.monotonic() > deadline:
                short = [t for t, p in self.publishers.items()
                         if p.get_subscription_count() < wanted]
                self.log.warning(f"playing although {short} have fewer than {wanted} "
                                 "subscribers")
                return
            time.sleep(0.02)

    def _play_once(self) -> None:
        """One pass over the selected part of the bag (ends early at shutdown)."""
        self.passes += 1
        wall0 = time.monotonic_ns()
        next_diag = wall0
        ticks = clock_ticks(self.start_ns, self.stop_ns, int(round(self.s.clock_period_s * NS))) \
            if self.clock_pub is not None else None
        stream = self.bag.messages(self.topics, start_ns=self.start_ns, stop_ns=self.stop_ns)
        for bag_t, msg in merge_clock(stream, ticks):
            now = _sleep_until(wall0 + int((bag_t - self.start_ns) / self.s.rate))
            if now is None:
                return
            if msg is None:
                self.clock_pub.publish(Clock(clock=stamps.to_time_msg(bag_t)))
            else:
                self.publishers[msg.topic].publish(msg.data)
                self.published += 1
            if now >= next_diag:
                next_diag = now + int(self.s.diagnostics_period_s * NS)
                self._report(bag_t)

    def _report(self, bag_t: int) -> None:
        self.diagnostics.publish([("player", diagnostics.OK, "playing", {
            "bag": str(self.bag.path), "bag_time_s": f"{(bag_t - self.bag.start_ns) / NS:.3f}",
            "published": self.published, "pass": self.passes})])

    def _linger(self) -> None:
        """Wait for the reliable subscribers' acknowledgements, one deadline for all."""
        end = time.monotonic() + self.s.linger_s
        for pub in self.publishers.values():
            left = end - time.monotonic()
            if left <= 0:
                break
            try:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * NS)))
            except Exception:  # noqa: BLE001 - best effort at the end
                pass


def _sleep(seconds: float) -> bool:
    """Sleep ``seconds`` of wall time; False if rclpy shut down meanwhile."""
    end = time.monotonic() + seconds
    while rclpy.ok():
        left = end - time.monotonic()
        if left <= 0:
            return True
        time.sleep(min(left, 0.05))
    return False


def _sleep_until(target_ns: int) -> int | None:
    """Sleep until monotonic time ``target_ns``; the time then, None at shutdown."""
    now = time.monotonic_ns()
    while now < target_ns:
        if not rclpy.ok():
            return None
        time.sleep(min(target_ns - now, 50_000_000) / NS)
        now = time.monotonic_ns()
    return now if rclpy.ok() else None


def main(args=None) -> int:
    rclpy.init(args=sys.argv if args is None else args)
    node = None
    bag = None
    code = 0
    try:
        node = rclpy.create_node("bag_player")
        settings: PlayerSettings = ros_params.declare(node, PlayerSettings)
        ros_params.reject_unknown_overrides(node)
        if not settings.bag_path:
            raise ParameterError("bag_path", "required: the bag directory to play")
        remap = parse_remap(settings.remap)
        bag = open_bag(settings.bag_path)
        Player(node, bag, settings, remap).play()
    except ParameterError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        code = 2
    except (PlayError, BagReadError) as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if bag is not None:
            bag.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
