"""Tests of the rosbag2-compatible MCAP bag layer (airbrake_ros.bag).

Messages are real rclpy messages serialised with ``rclpy.serialization.serialize_message``;
bags are read back with ``rosbags`` (AnyReader, which registers the types from the bag's
schemas), with ``mcap``'s own reader and with ``mcap_ros2``'s decoder.

Run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a private ``ROS_DOMAIN_ID``.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from airbrake_ros.bag import msgdef, qos as bag_qos
from airbrake_ros.ros import bag_qos as ros_bag_qos
from airbrake_ros.bag.msgdef import SEPARATOR, import_message_type, message_definition
from airbrake_ros.bag.reader import (
    BagNotFoundError,
    BagReadError,
    EmptyBagError,
    MissingMetadataError,
    bag_summary,
    read_messages,
)
from airbrake_ros.bag.layout import BAG_VERSION
from airbrake_ros.bag.writer import BagExistsError, BagWriter, BagWriterError

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure

T0 = 1_700_000_000_000_000_000  # log time origin of the synthetic bags (ns)

QOS_RELIABLE = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=10,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
)
QOS_BEST_EFFORT = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=5,
    reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
    deadline=Duration(seconds=0, nanoseconds=250_000_000),
    liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(seconds=2),
)
QOS_TRANSIENT = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
    lifespan=Duration(seconds=3, nanoseconds=5),
)
# What get_publishers_info_by_topic() reports for a default publisher.
QOS_OFFERED = QoSProfile(
    history=HistoryPolicy.UNKNOWN, depth=0,
    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
    deadline=Duration(nanoseconds=bag_qos.INFINITE_NS),
    lifespan=Duration(nanoseconds=bag_qos.INFINITE_NS),
    liveliness=LivelinessPolicy.AUTOMATIC,
    liveliness_lease_duration=Duration(nanoseconds=bag_qos.INFINITE_NS),
)


# ----------------------------------------------------------------------------- helpers
def _plain(value):
    """rclpy field value -> comparable plain Python (bytes of 'byte' fields -> int)."""
    if isinstance(value, bytes) and len(value) == 1:
        return value[0]
    if isinstance(value, (np.ndarray, list, tuple)) or type(value).__name__ == "array":
        return [_plain(v) for v in list(value)]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _equal(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def assert_same_message(rcl_msg, rb_msg, where: str = "msg") -> None:
    """Every field of the rclpy message equals the same field of the rosbags object."""
    for name in rcl_msg.get_fields_and_field_types():
        a = getattr(rcl_msg, name)
        b = getattr(rb_msg, name)
        here = f"{where}.{name}"
        if hasattr(a, "get_fields_and_field_types"):
            assert_same_message(a, b, here)
        elif isinstance(a, (list, tuple)) and a and hasattr(a[0], "get_fields_and_field_types"):
            assert len(a) == len(b), here
            for i, (x, y) in enumerate(zip(a, b)):
                assert_same_message(x, y, f"{here}[{i}]")
        else:
            pa, pb = _plain(a), _plain(b)
            if isinstance(pa, list):
                assert len(pa) == len(pb) and all(map(_equal, pa, pb)), f"{here}: {pa} != {pb}"
            else:
                assert _equal(pa, pb), f"{here}: {pa!r} != {pb!r}"


def _pressure(i: int) -> FluidPressure:
    msg = FluidPressure()
    msg.header.stamp = Time(sec=1_700_000_000 + i, nanosec=(i * 7919) % 1_000_000_000)
    msg.header.frame_id = f"chamber_{i % 3}"
    msg.fluid_pressure = 101_325.0 + 1234.5678 * i
    msg.variance = 0.25 + i / 1000.0
    return msg


def _diagnostics(i: int) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = Time(sec=i, nanosec=i * 1000)
    msg.header.frame_id = "bench"
    msg.status = [
        DiagnosticStatus(
            level=bytes([i % 4]),
            name=f"valve_{j}",
            message="ok" if j % 2 == 0 else "pressure lag ≥ 5 ms",  # non-ASCII on purpose
            hardware_id=f"hw-{j}",
            values=[KeyValue(key=f"k{k}", value=str(i * 10 + k)) for k in range(j + 1)],
        )
        for j in range(i % 3)
    ]
    return msg


def _clock(i: int) -> Clock:
    return Clock(clock=Time(sec=100 + i, nanosec=500_000_000))


def _write_sample_bag(directory: Path):
    """A bag with three topics and QoS kinds; returns the expected (topic, type, t, msg)."""
    expected = []
    with BagWriter(directory, custom_data={"rig": "bench-1"}) as writer:
        assert writer.add_topic("/brake/pressure", "sensor_msgs/msg/FluidPressure",
                                [QOS_RELIABLE]) == 1
        assert writer.add_topic("/diagnostics", "diagnostic_msgs/DiagnosticArray",
                                [QOS_BEST_EFFORT]) == 2
        assert writer.add_topic("/clock", "rosgraph_msgs/msg/Clock",
                                [QOS_TRANSIENT, QOS_OFFERED]) == 3
        t = T0
        for i in range(40):
            t += 1_000_000
            msg = _pressure(i)
            writer.write("/brake/pressure", serialize_message(msg), t, t - 500)
            expected.append(("/brake/pressure", "sensor_msgs/msg/FluidPressure", t, msg))
            if i % 4 == 0:
                t += 1000
                msg = _diagnostics(i)
                writer.write("/diagnostics", serialize_message(msg), t)
                expected.append(("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", t, msg))
            if i % 10 == 0:
                t += 1000
                msg = _clock(i)
                writer.write("/clock", serialize_message(msg), t)
                expected.append(("/clock", "rosgraph_msgs/msg/Clock", t, msg))
        # One late message: its log time lies before everything else; readers sort it first.
        late = _clock(99)
        writer.write("/clock", serialize_message(late), T0 - 5)
        expected.insert(0, ("/clock", "rosgraph_msgs/msg/Clock", T0 - 5, late))
    return expected


# ----------------------------------------------------------------------------- msgdef
def _share(pkg: str) -> Path:
    return Path(sys.prefix) / "share" / pkg / "msg"


def test_diagnostic_array_definition_lists_each_dependency_once():
    text = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    sections = text.split("\n" + SEPARATOR + "\n")
    headers = [s.split("\n", 1)[0] for s in sections[1:]]
    # rosbag2 order: dependencies of each message sorted, depth-first, each once.
    assert headers == [
        "MSG: diagnostic_msgs/DiagnosticStatus",
        "MSG: diagnostic_msgs/KeyValue",
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
    ]
    assert text.count(SEPARATOR) == 4
    files = {
        "root": _share("diagnostic_msgs") / "DiagnosticArray.msg",
        "MSG: diagnostic_msgs/DiagnosticStatus":
            _share("diagnostic_msgs") / "DiagnosticStatus.msg",
        "MSG: diagnostic_msgs/KeyValue": _share("diagnostic_msgs") / "KeyValue.msg",
        "MSG: std_msgs/Header": _share("std_msgs") / "Header.msg",
        "MSG: builtin_interfaces/Time": _share("builtin_interfaces") / "Time.msg",
    }
    assert sections[0] == files["root"].read_text()
    for section in sections[1:]:
        header, body = section.split("\n", 1)
        assert body == files[header].read_text(), header


def test_simple_definitions():
    clock = message_definition("rosgraph_msgs/msg/Clock")
    assert clock.startswith((_share("rosgraph_msgs") / "Clock.msg").read_text())
    assert clock.count(SEPARATOR) == 1 and "MSG: builtin_interfaces/Time\n" in clock
    pressure = message_definition("sensor_msgs/FluidPressure")  # short form accepted
    assert [line for line in pressure.splitlines() if line.startswith("MSG: ")] == [
        "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time",
    ]
    assert message_definition("builtin_interfaces/msg/Time") == (
        _share("builtin_interfaces") / "Time.msg"
    ).read_text()


def test_definition_parser_handles_msg_syntax(tmp_path, monkeypatch):
    """Arrays, bounds, constants, defaults, comments, same-package and bare Header types."""
    prefix = tmp_path / "prefix"
    msg_dir = prefix / "share" / "abtest_msgs" / "msg"
    msg_dir.mkdir(parents=True)
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    (index / "abtest_msgs").write_text("")
    (msg_dir / "Tricky.msg").write_text(textwrap.dedent("""\
        # A comment line with a type-looking word: geometry_msgs/Pose pose
        uint8 MODE_A = 0    # constant with spaces
        int32 LIMIT=-5
        string NAME="x # not a comment"
        Header header
        float64[] samples
        float64[3] fixed  # fixed array
        int16[<=8] bounded
        string<=10 short_name
        string<=4[2] short_names
        string label "default value" # default
        Inner[] inners
        Inner[<=2] few_inners
        abtest_msgs/msg/Inner one_inner
        builtin_interfaces/Duration timeout
        bool flag true
        """))
    (msg_dir / "Inner.msg").write_text("builtin_interfaces/Time stamp\nwstring text\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([str(prefix), sys.prefix]))

    deps = msgdef.msg_dependencies((msg_dir / "Tricky.msg").read_text(), "abtest_msgs")
    assert deps == ["abtest_msgs/Inner", "builtin_interfaces/Duration", "std_msgs/Header"]
    text = message_definition("abtest_msgs/msg/Tricky")
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert headers == [
        "MSG: abtest_msgs/Inner",
        "MSG: builtin_interfaces/Time",
        "MSG: builtin_interfaces/Duration",
        "MSG: std_msgs/Header",
    ]
    # The text parses in rosbags, the reader used for replay.
    from rosbags.typesys import get_types_from_msg

    types = get_types_from_msg(text, "abtest_msgs/msg/Tricky")
    assert {"abtest_msgs/msg/Tricky", "abtest_msgs/msg/Inner", "std_msgs/msg/Header"} <= set(types)

    (msg_dir / "Broken.msg").write_text("float64 ok\n%%% not a field\n")
    with pytest.raises(ValueError, match="cannot parse line 2"):
        message_definition("abtest_msgs/msg/Broken")
    (msg_dir / "Dangling.msg").write_text("Missing thing\n")
    with pytest.raises(LookupError,
                       match=r"abtest_msgs/msg/Missing.*needed by abtest_msgs/msg/Dangling"):
        message_definition("abtest_msgs/msg/Dangling")


def test_unknown_type_raises_lookup_error():
    with pytest.raises(LookupError) as err:
        message_definition("nope_msgs/msg/Missing")
    text = str(err.value)
    assert "nope_msgs/msg/Missing" in text and "Looked in" in text
    assert str(Path(sys.prefix) / "share" / "nope_msgs") in text
    with pytest.raises(LookupError, match="sensor_msgs/msg/NoSuchType"):
        message_definition("sensor_msgs/msg/NoSuchType")
    with pytest.raises(LookupError, match="nope_msgs"):
        import_message_type("nope_msgs/msg/Missing")
    with pytest.raises(LookupError, match="has no class 'NoSuchType'"):
        import_message_type("sensor_msgs/msg/NoSuchType")
    with pytest.raises(ValueError):
        message_definition("not a type")
    with pytest.raises(ValueError):
        import_message_type("sensor_msgs/msg/Fluid/Pressure")


def test_import_message_type():
    assert import_message_type("sensor_msgs/msg/FluidPressure") is FluidPressure
    assert import_message_type("rosgraph_msgs/Clock") is Clock


def test_type_description_hash_from_rosidl():
    h = msgdef.type_description_hash("diagnostic_msgs/msg/DiagnosticArray")
    assert h.startswith("RIHS01_") and len(h) == len("RIHS01_") + 64
    assert msgdef.type_description_hash("nope_msgs/msg/X") == ""


# ----------------------------------------------------------------------------- qos
def test_qos_round_trip_and_rosbag2_form():
    profiles = [QOS_RELIABLE, QOS_BEST_EFFORT, QOS_TRANSIENT, QOS_OFFERED]
    text = bag_qos.qos_profiles_to_yaml(profiles)
    back = ros_bag_qos.qos_profiles_from_yaml(text)
    assert back == profiles
    dicts = yaml.safe_load(text)
    assert dicts[0] == {
        "history": "keep_last", "depth": 10, "reliability": "reliable",
        "durability": "volatile",
        "deadline": {"sec": 0, "nsec": 0}, "lifespan": {"sec": 0, "nsec": 0},
        "liveliness": "system_default",
        "liveliness_lease_duration": {"sec": 0, "nsec": 0},
        "avoid_ros_namespace_conventions": False,
    }
    assert list(dicts[0]) == list(bag_qos._KEYS)  # rosbag2's key order
    assert dicts[1]["reliability"] == "best_effort"
    assert dicts[1]["deadline"] == {"sec": 0, "nsec": 250_000_000}
    assert dicts[2]["durability"] == "transient_local"
    assert dicts[2]["lifespan"] == {"sec": 3, "nsec": 5}
    # Infinite as rosbag2 on Jazzy writes it (RMW_DURATION_INFINITE split into sec/nsec).
    assert dicts[3]["history"] == "unknown" and dicts[3]["depth"] == 0
    assert dicts[3]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert bag_qos.qos_profiles_to_yaml([]) == "[]"
    assert ros_bag_qos.qos_profiles_from_yaml("") == [] == \
        ros_bag_qos.qos_profiles_from_yaml("[]")


def test_qos_reads_older_rosbag2_forms():
    # Metadata v4-8: integer policies; Foxy Fast DDS "infinite" 2147483647 s 4294967295 ns.
    legacy = textwrap.dedent("""\
        - history: 3
          depth: 0
          reliability: 2
          durability: 1
          deadline:
            sec: 2147483647
            nsec: 4294967295
          lifespan:
            sec: 2147483647
            nsec: 4294967295
          liveliness: 1
          liveliness_lease_duration:
            sec: 2147483647
            nsec: 4294967295
          avoid_ros_namespace_conventions: false""")
    (profile,) = ros_bag_qos.qos_profiles_from_yaml(legacy)
    assert profile.history == HistoryPolicy.UNKNOWN
    assert profile.reliability == ReliabilityPolicy.BEST_EFFORT
    assert profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert profile.liveliness == LivelinessPolicy.AUTOMATIC
    assert profile.deadline.nanoseconds == bag_qos.INFINITE_NS
    assert profile.liveliness_lease_duration.nanoseconds == bag_qos.INFINITE_NS
    (norm,) = bag_qos.parse_qos_profiles(legacy)
    assert norm["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    with pytest.raises(ValueError):
        bag_qos.parse_qos_profiles("- history: keep_last\n  depth: 1\n")
    with pytest.raises(ValueError):
        bag_qos.parse_qos_profiles("{not: [valid")


def test_qos_agrees_with_rosbags():
    """rosbags parses the channel text and the metadata.yaml list to identical profiles."""
    from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

    profiles = [QOS_RELIABLE, QOS_BEST_EFFORT, QOS_TRANSIENT, QOS_OFFERED]
    text = bag_qos.qos_profiles_to_yaml(profiles)
    from_text = parse_qos(text)
    from_list = parse_qos(bag_qos.qos_profiles_to_dicts(profiles))
    assert from_text == from_list
    assert dump_qos_v9(from_text) == bag_qos.qos_profiles_to_dicts(profiles)


def test_subscription_and_playback_qos():
    sub = ros_bag_qos.subscription_qos_for_offers([QOS_RELIABLE, QOS_TRANSIENT])
    assert sub.reliability == ReliabilityPolicy.RELIABLE
    assert sub.durability == DurabilityPolicy.VOLATILE
    sub = ros_bag_qos.subscription_qos_for_offers([QOS_RELIABLE, QOS_BEST_EFFORT])
    assert sub.reliability == ReliabilityPolicy.BEST_EFFORT
    assert ros_bag_qos.subscription_qos_for_offers([QOS_TRANSIENT]).durability == (
        DurabilityPolicy.TRANSIENT_LOCAL
    )
    play = ros_bag_qos.playback_qos_for_offers(bag_qos.qos_profiles_to_yaml([QOS_OFFERED]))
    assert play.history == HistoryPolicy.KEEP_LAST and play.depth == 10
    assert play.deadline.nanoseconds == bag_qos.INFINITE_NS


# ----------------------------------------------------------------------------- writer
def test_write_and_read_back(tmp_path):
    bag = tmp_path / "sample_bag"
    expected = _write_sample_bag(bag)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "sample_bag_0.mcap"]

    got = list(read_messages(bag))
    assert len(got) == len(expected) == 40 + 10 + 4 + 1
    expected_sorted = sorted(expected, key=lambda e: e[2])
    assert [g[:3] for g in got] == [e[:3] for e in expected_sorted]
    for (_, _, _, rb_msg), (_, _, _, rcl_msg) in zip(got, expected_sorted):
        assert_same_message(rcl_msg, rb_msg)
    # Topic filter.
    only = list(read_messages(bag, topics="/diagnostics"))
    assert [m[0] for m in only] == ["/diagnostics"] * 10
    with pytest.raises(BagReadError, match="no topic"):
        list(read_messages(bag, topics=["/nope"]))

    # metadata.yaml, as rosbag2 (Jazzy) writes it.
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert list(info) == [
        "version", "storage_identifier", "duration", "starting_time", "message_count",
        "topics_with_message_count", "compression_format", "compression_mode",
        "relative_file_paths", "files", "custom_data", "ros_distro",
    ]
    first, last = T0 - 5, max(e[2] for e in expected)
    assert info["version"] == BAG_VERSION == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["sample_bag_0.mcap"]
    assert info["starting_time"] == {"nanoseconds_since_epoch": first}
    assert info["duration"] == {"nanoseconds": last - first}
    assert info["message_count"] == 55
    assert info["compression_format"] == "" and info["compression_mode"] == ""
    assert info["files"] == [{
        "path": "sample_bag_0.mcap",
        "starting_time": {"nanoseconds_since_epoch": first},
        "duration": {"nanoseconds": last - first},
        "message_count": 55,
    }]
    assert info["custom_data"] == {"rig": "bench-1"}
    assert info["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {n: t["message_count"] for n, t in topics.items()} == {
        "/brake/pressure": 40, "/diagnostics": 10, "/clock": 5,
    }
    for name, type_name, profiles in [
        ("/brake/pressure", "sensor_msgs/msg/FluidPressure", [QOS_RELIABLE]),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", [QOS_BEST_EFFORT]),
        ("/clock", "rosgraph_msgs/msg/Clock", [QOS_TRANSIENT, QOS_OFFERED]),
    ]:
        meta = topics[name]["topic_metadata"]
        assert meta["type"] == type_name
        assert meta["serialization_format"] == "cdr"
        assert isinstance(meta["offered_qos_profiles"], list)  # v9: a list, not a string
        assert ros_bag_qos.qos_profiles_from_yaml(meta["offered_qos_profiles"]) == profiles
        assert meta["type_description_hash"] == msgdef.type_description_hash(type_name)

    summary = bag_summary(bag)
    assert summary["message_count"] == 55
    assert summary["counts"] == {"/brake/pressure": 40, "/diagnostics": 10, "/clock": 5}
    assert summary["types"] == [
        "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock",
        "sensor_msgs/msg/FluidPressure",
    ]
    assert summary["start_ns"] == first and summary["end_ns"] == last
    assert summary["duration_s"] == pytest.approx((last - first) / 1e9)
    assert summary["topics"]["/clock"]["qos"] == bag_qos.qos_profiles_to_dicts(
        [QOS_TRANSIENT, QOS_OFFERED])


def test_mcap_records_match_rosbag2(tmp_path):
    """Profile, schemas, channels, sequence numbers and payloads seen by mcap's reader."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "rec"
    expected = _write_sample_bag(bag)
    with open(bag / "rec_0.mcap", "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 55
        assert len(summary.chunk_indexes) >= 1
        assert all(c.compression == "zstd" for c in summary.chunk_indexes)
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {
            "sensor_msgs/msg/FluidPressure", "diagnostic_msgs/msg/DiagnosticArray",
            "rosgraph_msgs/msg/Clock",
        }
        for name, schema in schemas.items():
            assert schema.encoding == "ros2msg"
            assert schema.data.decode() == message_definition(name)
        channels = {c.topic: c for c in summary.channels.values()}
        for topic, profiles in [("/brake/pressure", [QOS_RELIABLE]),
                                ("/diagnostics", [QOS_BEST_EFFORT]),
                                ("/clock", [QOS_TRANSIENT, QOS_OFFERED])]:
            channel = channels[topic]
            assert channel.message_encoding == "cdr"
            assert ros_bag_qos.qos_profiles_from_yaml(
                channel.metadata["offered_qos_profiles"]) == profiles
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        metadata = list(reader.iter_metadata())
        assert [m.name for m in metadata] == ["rosbag2"]
        stored = yaml.safe_load(metadata[0].metadata["serialized_metadata"])
        assert stored == yaml.safe_load(
            (bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]

        by_topic: dict[str, list] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
            log_time_order=False
        ):
            by_topic.setdefault(channel.topic, []).append((message, decoded))
    written = {}
    for topic, type_name, t, msg in expected:
        written.setdefault(topic, []).append((t, msg))
    written["/clock"].append(written["/clock"].pop(0))  # the late message was written last
    for topic, records in by_topic.items():
        assert [m.sequence for m, _ in records] == list(range(1, len(records) + 1))
        assert [m.log_time for m, _ in records] == [t for t, _ in written[topic]]
        for (message, _), (t, msg) in zip(records, written[topic]):
            # Payloads are the CDR that rclpy produced and decode back with rclpy. (Bytes are
            # not compared with a fresh serialisation: CDR alignment padding is not zeroed.)
            assert deserialize_message(message.data, type(msg)) == msg
            if topic == "/brake/pressure":
                assert message.publish_time == t - 500
            else:
                assert message.publish_time == t
    first_decoded = by_topic["/brake/pressure"][0][1]  # mcap_ros2 reads our schema too
    assert first_decoded.fluid_pressure == _pressure(0).fluid_pressure


def test_reads_bags_written_by_rosbags(tmp_path):
    """The reader is not tied to our writer: a rosbags-written v9 MCAP bag reads too."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness
    from rosbags.interfaces import QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag = tmp_path / "foreign"
    profile = Qos(QosHistory.KEEP_LAST, 7, QosReliability.BEST_EFFORT,
                  QosDurability.VOLATILE, QosTime(0, 0), QosTime(0, 0),
                  QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection(
            "/clock", "rosgraph_msgs/msg/Clock",
            msgdef=message_definition("rosgraph_msgs/msg/Clock"),
            rihs01=msgdef.type_description_hash("rosgraph_msgs/msg/Clock"),
            offered_qos_profiles=[profile])
        for i in range(3):
            writer.write(conn, T0 + i, serialize_message(_clock(i)))
    got = list(read_messages(bag))
    assert [g[2] for g in got] == [T0, T0 + 1, T0 + 2]
    for (_, _, _, rb_msg), i in zip(got, range(3)):
        assert_same_message(_clock(i), rb_msg)
    summary = bag_summary(bag)
    assert summary["counts"] == {"/clock": 3}
    (qos_dict,) = summary["topics"]["/clock"]["qos"]
    assert ros_bag_qos.qos_from_dict(qos_dict).reliability == ReliabilityPolicy.BEST_EFFORT
    assert qos_dict["depth"] == 7


def test_refuses_to_overwrite(tmp_path):
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:
        writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        writer.write("/clock", serialize_message(_clock(1)), T0)
    before = (bag / "bag_0.mcap").read_bytes()
    with pytest.raises(BagExistsError, match="not empty"):
        BagWriter(bag)
    assert (bag / "bag_0.mcap").read_bytes() == before
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError):
        BagWriter(stray)
    (tmp_path / "plainfile").write_text("x")
    with pytest.raises(BagExistsError):
        BagWriter(tmp_path / "plainfile")
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    with BagWriter(empty, storage_name="custom") as writer:
        writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    assert (empty / "custom.mcap").is_file()
    assert bag_summary(empty, allow_empty=True)["files"][0]["path"] == "custom.mcap"


def test_writer_misuse_errors(tmp_path):
    writer = BagWriter(tmp_path / "bag", compression="lz4")
    writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    with pytest.raises(BagWriterError, match="already added"):
        writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    with pytest.raises(BagWriterError, match="add_topic"):
        writer.write("/not_added", b"\x00\x01\x00\x00", T0)
    with pytest.raises(LookupError, match="nope_msgs/msg/Missing"):
        writer.add_topic("/x", "nope_msgs/msg/Missing")
    with pytest.raises(ValueError):
        writer.add_topic("/y", "rosgraph_msgs/msg/Clock", "- history: [unterminated")
    writer.write("/clock", serialize_message(_clock(0)), T0)
    writer.close()
    writer.close()  # idempotent
    with pytest.raises(BagWriterError, match="closed"):
        writer.write("/clock", serialize_message(_clock(1)), T0 + 1)
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "other", compression="bz2")
    assert [m[2] for m in read_messages(tmp_path / "bag")] == [T0]


def test_context_manager_closes_on_exception(tmp_path):
    bag = tmp_path / "bag"
    with pytest.raises(RuntimeError, match="boom"):
        with BagWriter(bag) as writer:
            writer.add_topic("/p", "sensor_msgs/msg/FluidPressure")
            writer.write("/p", serialize_message(_pressure(3)), T0)
            raise RuntimeError("boom")
    assert bag_summary(bag)["counts"] == {"/p": 1}


def test_empty_and_missing_bags(tmp_path):
    bag = tmp_path / "empty"
    with BagWriter(bag) as writer:
        writer.add_topic("/p", "sensor_msgs/msg/FluidPressure", [QOS_RELIABLE])
    with pytest.raises(EmptyBagError, match="no messages"):
        bag_summary(bag)
    summary = bag_summary(bag, allow_empty=True)
    assert summary["message_count"] == 0 and summary["counts"] == {"/p": 0}
    assert list(read_messages(bag)) == []
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["starting_time"]["nanoseconds_since_epoch"] == 2**63 - 1  # as rosbag2

    with pytest.raises(BagNotFoundError):
        bag_summary(tmp_path / "does_not_exist")
    with pytest.raises(BagNotFoundError):
        read_messages(tmp_path / "does_not_exist")
    crashed = tmp_path / "crashed"
    crashed.mkdir()
    (crashed / "crashed_0.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(MissingMetadataError, match="did not close"):
        bag_summary(crashed)
    with pytest.raises(MissingMetadataError):
        read_messages(crashed)


def test_summary_detects_metadata_channel_mismatch(tmp_path):
    """rosbags silently yields nothing when metadata.yaml and the channel disagree."""
    bag = tmp_path / "bag"
    with BagWriter(bag) as writer:
        writer.add_topic("/p", "sensor_msgs/msg/FluidPressure", [QOS_RELIABLE])
        writer.write("/p", serialize_message(_pressure(0)), T0)
    meta_path = bag / "metadata.yaml"
    document = yaml.safe_load(meta_path.read_text())
    profiles = document["rosbag2_bagfile_information"]["topics_with_message_count"][0][
        "topic_metadata"]["offered_qos_profiles"]
    profiles[0]["depth"] = 11
    meta_path.write_text(yaml.safe_dump(document, sort_keys=False))
    with pytest.raises(BagReadError, match="disagree"):
        bag_summary(bag)


def test_flush_interval_puts_slow_topics_on_disk(tmp_path):
    writer = BagWriter(tmp_path / "bag", flush_interval_s=0.05)
    writer.add_topic("/clock", "rosgraph_msgs/msg/Clock")
    writer.write("/clock", serialize_message(_clock(0)), T0)
    time.sleep(0.06)
    writer.write("/clock", serialize_message(_clock(1)), T0 + 1)  # closes the chunk
    with open(writer.storage_path, "rb") as handle:  # the file is still open for writing
        stamps = _stream_log_times(handle)
    assert stamps == [T0, T0 + 1]
    writer.close()


def _stream_log_times(handle) -> list[int]:
    """Log times of the intact messages of an unfinished MCAP file."""
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader, breakup_chunk

    times = []
    try:
        for record in StreamReader(handle, skip_magic=False).records:
            if isinstance(record, Chunk):
                times.extend(r.log_time for r in breakup_chunk(record) if isinstance(r, Message))
            elif isinstance(record, Message):
                times.append(record.log_time)
    except Exception:  # noqa: BLE001 - the file ends in the middle of a record
        pass
    return times


def test_sigkill_loses_at_most_the_open_chunk(tmp_path):
    """A writer killed with SIGKILL leaves every finished chunk readable on disk."""
    import airbrake_ros

    bag = tmp_path / "killed"
    payload = serialize_message(_pressure(1))
    count = 20_000
    script = textwrap.dedent(f"""
        import sys, time
        from airbrake_ros.bag.writer import BagWriter
        w = BagWriter({str(bag)!r}, chunk_size_bytes=16 * 1024, flush_interval_s=None)
        w.add_topic("/p", "sensor_msgs/msg/FluidPressure")
        payload = {payload!r}
        for i in range({count}):
            w.write("/p", payload, {T0} + i)
        print("written", flush=True)
        time.sleep(60)
        """)
    env = dict(os.environ)
    package_root = str(Path(airbrake_ros.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(
        [package_root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, env=env)
    try:
        assert child.stdout.readline().strip() == b"written"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    with pytest.raises(MissingMetadataError):
        bag_summary(bag)
    with open(bag / "killed_0.mcap", "rb") as handle:
        stamps = _stream_log_times(handle)
    per_chunk = 16 * 1024 // (31 + len(payload)) + 1
    assert count - per_chunk <= len(stamps) < count
    assert stamps == [T0 + i for i in range(len(stamps))]


# ----------------------------------------------------------------------------- live
def test_record_live_publisher_with_raw_subscription(tmp_path, ros_domain_id):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    topic = f"/ab_bag_test_{os.getpid()}/pressure"
    n_messages = 50
    context = Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    writer = None
    try:
        pub_node = rclpy.create_node("ab_bag_test_pub", context=context)
        rec_node = rclpy.create_node("ab_bag_test_rec", context=context)
        executor.add_node(pub_node)
        executor.add_node(rec_node)
        pub_qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
        publisher = pub_node.create_publisher(FluidPressure, topic, pub_qos)

        deadline = time.monotonic() + 10.0
        offers = []
        while not offers and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            offers = ros_bag_qos.offered_qos_profiles(rec_node, topic)
        assert offers, "publisher not discovered"

        writer = BagWriter(tmp_path / "live")
        writer.add_topic(topic, "sensor_msgs/msg/FluidPressure", offers)
        received = []

        def on_message(data: bytes) -> None:
            assert isinstance(data, bytes)
            writer.write(topic, data, rec_node.get_clock().now().nanoseconds)
            received.append(data)

        rec_node.create_subscription(
            FluidPressure, topic, on_message, ros_bag_qos.subscription_qos_for_offers(offers),
            raw=True)
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert publisher.get_subscription_count() >= 1, "subscription did not match"

        sent = []

        def publish() -> None:
            if len(sent) < n_messages:
                msg = _pressure(len(sent))
                publisher.publish(msg)
                sent.append(msg)

        pub_node.create_timer(0.01, publish)
        end = time.monotonic() + 1.0
        while time.monotonic() < end or (
            len(received) < n_messages and time.monotonic() < deadline
        ):
            executor.spin_once(timeout_sec=0.02)
        writer.close()
    finally:
        if writer is not None:
            writer.close()
        executor.shutdown()
        rclpy.shutdown(context=context)

    assert len(sent) == n_messages
    assert len(received) == n_messages
    assert [deserialize_message(d, FluidPressure) for d in received] == sent  # raw CDR
    got = list(read_messages(tmp_path / "live"))
    assert len(got) == n_messages
    stamps = [t for _, _, t, _ in got]
    assert stamps == sorted(stamps)
    for (name, type_name, _, rb_msg), msg in zip(got, sent):
        assert (name, type_name) == (topic, "sensor_msgs/msg/FluidPressure")
        assert_same_message(msg, rb_msg)
    summary = bag_summary(tmp_path / "live")
    (qos_dict,) = summary["topics"][topic]["qos"]
    # Offered profile as discovered: history unknown, depth 0, infinite durations.
    assert qos_dict["history"] == "unknown" and qos_dict["depth"] == 0
    assert qos_dict["reliability"] == "reliable" and qos_dict["durability"] == "volatile"
    assert qos_dict["deadline"] == {"sec": 9223372036, "nsec": 854775807}


# ----------------------------------------------------------------------------- custom
def test_airbrake_valve_command(tmp_path):
    msg_module = pytest.importorskip("airbrake_msgs.msg")
    valve_command = getattr(msg_module, "ValveCommand", None)
    if valve_command is None:
        pytest.skip("airbrake_msgs has no ValveCommand")
    assert import_message_type("airbrake_msgs/msg/ValveCommand") is valve_command
    text = message_definition("airbrake_msgs/msg/ValveCommand")
    headers = [line for line in text.splitlines() if line.startswith("MSG: ")]
    assert len(headers) == len(set(headers))
    assert "MSG: std_msgs/Header" in headers and "MSG: builtin_interfaces/Time" in headers

    messages = []
    for i in range(5):
        msg = valve_command()
        values = {
            "sequence": i + 1, "u": -1.0 + 0.4 * i, "supply_duty": 0.1 * i,
            "exhaust_duty": 0.05 * i, "mode": i % 3, "controller": "gs_mpc",
        }
        for name, value in values.items():
            if hasattr(msg, name):
                setattr(msg, name, value)
        if hasattr(msg, "header"):
            msg.header.stamp = Time(sec=10 + i, nanosec=i)
            msg.header.frame_id = "valve"
        messages.append(msg)
    bag = tmp_path / "valve"
    with BagWriter(bag) as writer:
        writer.add_topic("/brake/valve_command", "airbrake_msgs/msg/ValveCommand",
                         [QOS_RELIABLE])
        for i, msg in enumerate(messages):
            writer.write("/brake/valve_command", serialize_message(msg), T0 + i)
    got = list(read_messages(bag))
    assert [g[1] for g in got] == ["airbrake_msgs/msg/ValveCommand"] * 5
    for (_, _, _, rb_msg), msg in zip(got, messages):
        assert_same_message(msg, rb_msg)
    assert bag_summary(bag)["counts"] == {"/brake/valve_command": 5}
