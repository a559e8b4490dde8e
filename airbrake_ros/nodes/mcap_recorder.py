"""``mcap_recorder``: records topics into a rosbag2-compatible MCAP bag.

Topics are chosen by list (``topics``) and/or regular expression (``topic_regex``); with
neither, every topic is recorded except those matching ``exclude_regex``. The graph is
scanned every ``discovery_period_s`` so that topics appearing later are recorded too.
Subscriptions are ``raw``: the CDR bytes go to the bag unchanged, with the QoS the
publishers offer (recorded in the bag so that a player can offer it again).

Diagnostics list each recorded topic with the number of publishers matched and messages
written, which is how ``airbrake bench`` knows that recording has really begun, and the
messages DDS reports lost on the way (``lost:<topic>``: a publisher's history overwrote
them before this recorder acknowledged them). Under ``use_sim_time`` (a lockstep bench)
the subscriptions keep every message until it is taken (keep-all): a busy recorder holds
its publishers back rather than lose anything (measured: after a 2 s SIGSTOP, a
controller's backlog went out at 8 commands/s against the keep-all recorder, 258 against
a keep-last one, so a realtime bench keeps ``queue_depth``). Whatever is lost is counted,
reported at once (WARN), and written into the bag's ``metadata.yaml`` at the close
(``custom_data``: ``recorder.lost_messages``, the total, and ``recorder.lost_by_topic``),
where ``airbrake bench`` checks it.

Files: zstd chunks of ``chunk_size_bytes``, closed at least every ``flush_period_s`` (so a
SIGKILL loses at most that much: the rest is in the kernel), split into ``<dir>_1.mcap``,
... by ``max_bag_size_bytes`` / ``max_bag_duration_s``. After a crash, ``airbrake bag
recover DIR`` closes the bag. A storage failure (disk full, permission, I/O error) is
reported on ``/diagnostics`` (level ERROR, ``write_error``, ``dropped_messages``); what is
on disk stays there, and every ``write_retry_period_s`` the recorder tries to continue in
a new file of the same bag. At shutdown the bag is closed (broken files repaired); if that
fails the process exits with code 1 and says how to recover.
"""

from __future__ import annotations

import os
import re
import sys
import time
from dataclasses import dataclass

from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.qos import HistoryPolicy

from airbrake_ros.bag.msgdef import import_message_type
from airbrake_ros.bag.writer import BagStorageError, BagWriter
from airbrake_ros.core.parameters import ParameterError, ParameterSet, param
from airbrake_ros.ros import diagnostics, stamps
from airbrake_ros.ros import params as ros_params
from airbrake_ros.ros.bag_qos import offered_qos_profiles, subscription_qos_for_offers
from airbrake_ros.ros.executor import run


@dataclass(frozen=True)
class RecorderSettings(ParameterSet):
    output_directory: str = param("", "bag directory to create; empty = "
                                  "bags/rosbag2_<date>_<time> in the working directory")
    topics: list = param([], "topics to record (relative names resolve in the "
                         "recorder's namespace)", item=str)
    topic_regex: str = param("", "also record every topic matching this regular "
                             "expression")
    exclude_regex: str = param("^/parameter_events$", "never record topics matching this")
    discovery_period_s: float = param(0.5, "period of the scan for new topics", low=0.05,
                                      high=60.0)
    compression: str = param("zstd", "chunk compression", choices=("zstd", "lz4", "none"))
    chunk_size_bytes: int = param(64 * 1024, "MCAP chunk size: smaller loses less on a "
                                  "crash", low=1024, high=64 * 1024 * 1024)
    custom_data: list = param([], "key=value strings stored in metadata.yaml custom_data "
                              "(what the experiment was, for later analysis)", item=str)
    flush_period_s: float = param(0.05, "the open chunk is written out at least this "
                                  "often: what a crash can lose", low=0.01, high=60.0)
    diagnostics_period_s: float = param(0.5, "period of /diagnostics", low=0.05, high=60.0)
    max_bag_size_bytes: int = param(0, "start a new file of the bag once a file reaches "
                                    "this size; 0 = never", low=0, high=2**62)
    max_bag_duration_s: float = param(0.0, "start a new file once a file spans this much "
                                      "log time; 0 = never", low=0.0, high=1.0e7)
    queue_depth: int = param(1000, "subscription queue per topic: what DDS buffers while "
                             "the recorder is busy", low=1, high=1_000_000)
    write_retry_period_s: float = param(1.0, "after a storage failure, try a new file this "
                                        "often", low=0.05, high=3600.0)
    fsync: bool = param(False, "fsync every chunk (against power loss; a process crash "
                        "loses nothing the kernel has)")
    realtime_priority: int = param(0, "SCHED_FIFO priority of every thread of the "
                                   "recorder (needs root or CAP_SYS_NICE); 0 = normal "
                                   "scheduling. Keeps the recorder (and so the 0.1 s crash "
                                   "bound) on time when other processes load the CPU",
                                   low=0, high=99)


_BURST = 256  # messages taken per callback beyond the one delivered


def set_realtime_priority(priority: int) -> str:
    """Put every thread of this process (rclpy's and the middleware's, which receive the
    data) under SCHED_FIFO ``priority``; threads created later inherit it. Returns what
    was done, for diagnostics."""
    if priority <= 0:
        return "normal"
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        tids = [0]
    try:
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:
                pass  # a thread that just ended
    except (PermissionError, AttributeError, OSError) as exc:
        return f"normal (SCHED_FIFO refused: {exc})"
    return f"fifo {priority}"


class McapRecorderNode(Node):
    def __init__(self, **node_options):
        super().__init__("mcap_recorder", **node_options)
        s = self.settings = ros_params.declare(self, RecorderSettings)
        ros_params.reject_unknown_overrides(self)
        # the graph's names are resolved: so are the wanted ones (``-r __ns:=`` moves both)
        self._topics = {self.resolve_topic_name(t) for t in s.topics}
        try:
            self._include = re.compile(s.topic_regex) if s.topic_regex else None
            self._exclude = re.compile(s.exclude_regex) if s.exclude_regex else None
        except re.error as exc:
            raise ParameterError("topic_regex", f"not a regular expression: {exc}") from None
        custom = {}
        for entry in s.custom_data:
            key, sep, value = entry.partition("=")
            if not sep or not key:
                raise ParameterError("custom_data", f"{entry!r} is not 'key=value'")
            custom[key] = value
        directory = s.output_directory or os.path.join(
            "bags", time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
        try:
            self.writer = BagWriter(directory, compression=s.compression,
                                    chunk_size_bytes=s.chunk_size_bytes,
                                    flush_interval_s=s.flush_period_s,
                                    custom_data=custom,
                                    max_file_size_bytes=s.max_bag_size_bytes,
                                    max_file_duration_s=s.max_bag_duration_s,
                                    fsync=s.fsync)
        except (OSError, FileExistsError, ValueError) as exc:
            raise ParameterError("output_directory", str(exc)) from None
        self.directory = directory
        self.scheduling = set_realtime_priority(s.realtime_priority)
        self._recorded: dict[str, object] = {}
        self._counts: dict[str, int] = {}
        self._lost: dict[str, int] = {}       # topic -> messages DDS reported lost
        self._dropped = 0
        self._write_error = ""
        self._failures = 0
        self._closed = False
        self.close_error = ""
        self.diagnostics = diagnostics.Diagnostics(self)
        # Wall-clock timers: under use_sim_time a sim-time timer would not fire before the
        # simulator starts /clock, and the simulator waits for the recorder to match.
        wall = stamps.steady_clock()
        self.create_timer(s.discovery_period_s, self._discover, clock=wall)
        self.create_timer(s.diagnostics_period_s, self._publish_diagnostics, clock=wall)
        self.create_timer(s.flush_period_s, self._flush, clock=wall)
        self.create_timer(s.write_retry_period_s, self._retry, clock=wall)
        self._discover()
        if s.realtime_priority and not self.scheduling.startswith("fifo"):
            self.get_logger().warning(f"realtime_priority {s.realtime_priority} not "
                                      f"applied: {self.scheduling}")
        self.get_logger().info(f"recording into {directory} ({self.scheduling})")

    def _wanted(self, topic: str) -> bool:
        if self._exclude is not None and self._exclude.search(topic):
            return topic in self._topics
        if not self._topics and self._include is None:
            return True
        return topic in self._topics or (self._include is not None
                                     and bool(self._include.search(topic)))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recorded or not self._wanted(topic):
                continue
            if len(types) != 1:
                self.get_logger().warning(
                    f"not recording {topic}: several types {types}",
                    throttle_duration_sec=10.0)
                continue
            offered = offered_qos_profiles(self, topic)
            if not offered:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            try:
                msg_type = import_message_type(types[0])
            except (LookupError, ImportError) as exc:
                self.get_logger().error(f"not recording {topic}: {exc}",
                                        throttle_duration_sec=10.0)
                continue
            try:
                self.writer.add_topic(topic, types[0], offered)
            except LookupError as exc:  # no .msg definition installed for the type
                self.get_logger().error(f"not recording {topic}: {exc}",
                                        throttle_duration_sec=10.0)
                continue
            self._counts[topic] = 0
            self._lost[topic] = 0
            holder: list = []
            qos = subscription_qos_for_offers(offered, depth=self.settings.queue_depth)
            if self.get_parameter("use_sim_time").value:
                qos.history = HistoryPolicy.KEEP_ALL   # lockstep: never drop one
            subscription = self.create_subscription(
                msg_type, topic, self._make_callback(topic, holder), qos, raw=True,
                event_callbacks=SubscriptionEventCallbacks(
                    message_lost=self._make_lost_callback(topic)))
            holder.append(subscription)
            self._recorded[topic] = subscription

    def _make_callback(self, topic: str, holder: list):
        """The raw callback of one topic. After the message the executor delivers, it
        takes what else is already queued on the subscription (up to ``_BURST``): the
        executor's cost per callback is several times that of a take, so under load this
        is what keeps the recorder ahead of its queues."""
        writer, counts = self.writer, self._counts
        if self.get_parameter("use_sim_time").value:
            clock = self.get_clock()

            def now_ns() -> int:
                return clock.now().nanoseconds
        else:
            now_ns = time.time_ns  # the system clock, as the node's ROS clock, cheaper

        def on_message(data: bytes) -> None:
            try:
                writer.write(topic, data, now_ns())
            except BagStorageError as exc:
                self._storage_failed(exc)
                self._dropped += 1
                return
            counts[topic] += 1
            if not holder:
                return
            sub = holder[0]
            taken = 0
            try:
                while taken < _BURST:
                    with sub.handle:
                        more = sub.handle.take_message(sub.msg_type, True)
                    if more is None:
                        break
                    taken += 1
                    writer.write(topic, more[0], now_ns())
            except BagStorageError as exc:
                self._storage_failed(exc)
                self._dropped += 1
            except Exception:  # noqa: BLE001 - shutting down: the executor takes the rest
                pass
            counts[topic] += taken
        return on_message

    def _make_lost_callback(self, topic: str):
        def on_lost(info) -> None:
            first = self._lost[topic] == 0
            self._lost[topic] = info.total_count
            self.get_logger().warning(
                f"{info.total_count_change} messages of {topic} lost before they reached "
                f"the recorder ({info.total_count} so far)", throttle_duration_sec=1.0)
            if first:
                self._publish_diagnostics()   # a change of level at once
        return on_lost

    @property
    def lost_total(self) -> int:
        return sum(self._lost.values())

    # --- storage failures -------------------------------------------------------------
    def _storage_failed(self, exc: BagStorageError) -> None:
        message = str(exc)
        if message != self._write_error:
            self._failures += 1
            self._write_error = message
            self.get_logger().error(f"cannot write the bag: {message}; retrying every "
                                    f"{self.settings.write_retry_period_s} s")
            self._publish_diagnostics()

    def _flush(self) -> None:
        if self._closed or self.writer.failed is not None:
            return
        try:
            self.writer.flush()
        except BagStorageError as exc:
            self._storage_failed(exc)

    def _retry(self) -> None:
        if self._closed or self.writer.failed is None:
            return
        try:
            path = self.writer.split()
        except BagStorageError as exc:
            self._storage_failed(exc)
            return
        self.get_logger().warning(f"storage works again: recording continues in {path} "
                                  f"({self._dropped} messages were dropped)")
        self._write_error = ""

    def _publish_diagnostics(self) -> None:
        values = {}
        for topic, sub in self._recorded.items():
            values[f"matched_publishers:{topic}"] = sub.get_publisher_count() \
                if hasattr(sub, "get_publisher_count") else -1
            values[f"messages:{topic}"] = self._counts[topic]
            values[f"lost:{topic}"] = self._lost.get(topic, 0)
        values["directory"] = self.directory
        values["lost_messages"] = self.lost_total
        values["messages_total"] = sum(self._counts.values())
        values["dropped_messages"] = self._dropped
        values["storage_failures"] = self._failures
        values["files"] = len(self.writer.storage_paths)
        values["current_file"] = self.writer.storage_path.name
        values["scheduling"] = self.scheduling
        if self.writer.failed is not None or self._write_error:
            values["write_error"] = self._write_error
            level, message = diagnostics.ERROR, (
                f"cannot write the bag ({self._write_error}); {self._dropped} messages "
                "dropped, everything before is on disk")
        elif self._dropped or self.lost_total:
            lost = ", ".join(f"{t} {n}" for t, n in sorted(self._lost.items()) if n)
            level, message = diagnostics.WARN, (
                f"recording {len(self._recorded)} topics; "
                + "; ".join(part for part in (
                    f"{self._dropped} messages dropped during a storage failure"
                    if self._dropped else "",
                    f"{self.lost_total} messages lost before they reached the recorder "
                    f"({lost})" if self.lost_total else "") if part))
        else:
            level, message = diagnostics.OK, f"recording {len(self._recorded)} topics"
        self.diagnostics.publish([("recorder", level, message, values)])

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            # print, not the ROS logger: on SIGINT the context is already shut down here
            self.writer.set_custom_data("recorder.lost_messages", str(self.lost_total))
            self.writer.set_custom_data("recorder.lost_by_topic", ",".join(
                f"{t}={n}" for t, n in sorted(self._lost.items()) if n))
            try:
                self.writer.close()
            except BagStorageError as exc:
                self.close_error = str(exc)
                print(f"[mcap_recorder] error: {exc}", file=sys.stderr, flush=True)
                return
            dropped = f", {self._dropped} dropped during storage failures" \
                if self._dropped else ""
            if self.lost_total:
                dropped += f", {self.lost_total} lost before they reached the recorder"
            print(f"[mcap_recorder] bag closed: {sum(self._counts.values())} messages in "
                  f"{self.directory}{dropped}", flush=True)


_nodes: list[McapRecorderNode] = []


def _factory() -> McapRecorderNode:
    node = McapRecorderNode()
    _nodes.append(node)
    return node


def main(args=None) -> int:
    code = run(_factory, args)
    if code == 0 and any(node.close_error for node in _nodes):
        return 1
    return code


if __name__ == "__main__":
    raise SystemExit(main())
