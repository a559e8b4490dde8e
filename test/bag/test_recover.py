"""Recovery of bags that were not closed, splitting, storage failures (no DDS).

``airbrake_ros.bag.recover`` against files cut at every kind of place (SIGKILL of a real
writer process, truncation inside a record, damaged chunks, garbage), split bags, and the
writer's behaviour when the storage fails (disk full simulated below the writer).
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import FluidPressure

from airbrake_ros.bag import writer as writer_mod
from airbrake_ros.bag.layout import IN_PROGRESS_FILE, bag_files
from airbrake_ros.bag.reader import (
    BagReadError,
    MissingMetadataError,
    TruncatedBagError,
    bag_info,
    bag_summary,
    open_bag,
    read_messages,
)
from airbrake_ros.bag.recover import RecoveryError, recover_bag, scan_mcap
from airbrake_ros.bag.writer import BagStorageError, BagWriter

T0 = 1_700_000_000_000_000_000
TYPE = "sensor_msgs/msg/FluidPressure"


def _payload(i: int) -> bytes:
    msg = FluidPressure()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(T0 + i * 1_000_000, 10**9)
    msg.header.frame_id = "chamber"
    msg.fluid_pressure = 101_325.0 + i
    return serialize_message(msg)


def _values(bag: Path, topic: str = "/p") -> list[float]:
    return [m.fluid_pressure for t, _, _, m in read_messages(bag) if t == topic]


def _write(bag: Path, n: int, *, close: bool = True, **kwargs) -> BagWriter:
    writer = BagWriter(bag, **kwargs)
    writer.add_topic("/p", TYPE)
    writer.add_topic("/q", TYPE)
    for i in range(n):
        writer.write("/p" if i % 4 else "/q", _payload(i), T0 + i * 1_000_000)
    if close:
        writer.close()
    return writer


def _env():
    import airbrake_ros

    env = dict(os.environ)
    root = str(Path(airbrake_ros.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([root] + ([env["PYTHONPATH"]]
                                                  if env.get("PYTHONPATH") else []))
    return env


# ----------------------------------------------------------------------------- SIGKILL
def test_sigkilled_writer_is_recovered_to_a_closed_indexed_bag(tmp_path):
    bag = tmp_path / "killed"
    count = 12_000
    script = textwrap.dedent(f"""
        import time
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import FluidPressure
        from airbrake_ros.bag.writer import BagWriter
        w = BagWriter({str(bag)!r}, chunk_size_bytes=16 * 1024, flush_interval_s=None,
                      custom_data={{"rig": "bench-2"}}, max_file_size_bytes=60_000)
        w.add_topic("/p", "{TYPE}")
        m = FluidPressure()
        for i in range({count}):
            m.fluid_pressure = float(i)
            w.write("/p", serialize_message(m), {T0} + i * 1000)
        print(len(w.storage_paths), flush=True)
        time.sleep(60)
        """)
    child = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                             env=_env())
    try:
        n_files = int(child.stdout.readline())
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    assert n_files >= 3
    assert (bag / IN_PROGRESS_FILE).is_file()
    with pytest.raises(MissingMetadataError, match="airbrake bag recover"):
        bag_summary(bag)

    report = recover_bag(bag)
    statuses = [f.status for f in report.files]
    assert statuses == ["intact"] * (n_files - 1) + ["repaired"], report.format()
    assert report.metadata_action == "written"
    assert (bag / f"killed_{n_files - 1}.mcap.orig").is_file()  # the original is kept
    assert not (bag / IN_PROGRESS_FILE).exists()
    values = _values(bag)
    # everything but the chunk in progress (16 KiB of ~40-byte messages) is back, in order
    assert count - 16 * 1024 // 40 - 1 <= len(values) < count
    assert values == [float(i) for i in range(len(values))]
    summary = bag_summary(bag)
    assert summary["custom_data"] == {"rig": "bench-2"}  # from recording_in_progress.yaml
    assert len(summary["files"]) == n_files
    assert bag_info(bag)["problems"] == []
    # mcap's own seeking reader opens every file now
    from mcap.reader import make_reader
    for f in bag_files(bag):
        with open(f, "rb") as handle:
            assert make_reader(handle).get_summary().statistics.message_count > 0
    # sequence numbers survive the rewrite
    with open(bag / f"killed_{n_files - 1}.mcap", "rb") as handle:
        seqs = [m.sequence for _, _, m in make_reader(handle).iter_messages()]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    # a second run finds nothing to do
    again = recover_bag(bag)
    assert not again.changed and again.message_count == len(values)


@pytest.mark.parametrize("cut", ["in_header", "in_record", "after_chunk", "magic_only"])
def test_truncation_anywhere(tmp_path, cut):
    bag = tmp_path / "b"
    _write(bag, 3000, chunk_size_bytes=4096)
    mcap = bag / "b_0.mcap"
    data = mcap.read_bytes()
    scan = scan_mcap(mcap)
    assert scan.complete and scan.message_count == 3000
    # cut points: inside a record header, inside a chunk record, at a record boundary
    from mcap.reader import make_reader
    with open(mcap, "rb") as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    mid = chunks[len(chunks) // 2]
    size = {"in_header": mid.chunk_start_offset + 4,
            "in_record": mid.chunk_start_offset + mid.chunk_length // 2,
            "after_chunk": mid.chunk_start_offset + mid.chunk_length,
            "magic_only": 8}[cut]
    mcap.write_bytes(data[:size])
    with pytest.raises(TruncatedBagError, match="airbrake bag recover"):
        bag_summary(bag)  # metadata.yaml exists but the file is cut
    if cut == "magic_only":
        with pytest.raises(RecoveryError, match="no MCAP data"):
            recover_bag(bag)
        return
    report = recover_bag(bag, keep_original=False)
    (f,) = report.files
    assert f.status == "repaired" and report.metadata_action == "rewritten"
    assert not (bag / "b_0.mcap.orig").exists()
    kept = sum(1 for c in chunks if c.chunk_start_offset + c.chunk_length <= size)
    expected = sum(_chunk_messages(data, c) for c in chunks[:kept])
    assert report.message_count == expected > 0
    assert bag_summary(bag)["message_count"] == expected
    assert len(list(read_messages(bag))) == expected


def _chunk_messages(data: bytes, chunk_index) -> int:
    """Messages of one chunk, from its MessageIndex records (opcode 0x07)."""
    import struct
    pos = chunk_index.chunk_start_offset + chunk_index.chunk_length
    end = pos + chunk_index.message_index_length
    n = 0
    while pos < end:
        op, length = struct.unpack_from("<BQ", data, pos)
        if op == 0x07:
            (nbytes,) = struct.unpack_from("<I", data, pos + 9 + 2)
            n += nbytes // 16
        pos += 9 + length
    return n


def test_damaged_chunk_and_garbage_are_skipped(tmp_path):
    bag = tmp_path / "d"
    _write(bag, 4000, chunk_size_bytes=4096)
    mcap = bag / "d_0.mcap"
    data = bytearray(mcap.read_bytes())
    from mcap.reader import make_reader
    with open(mcap, "rb") as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    # flip bytes inside the compressed data of chunk 3 (its CRC no longer matches)
    c3 = chunks[3]
    for k in range(40, 60):
        data[c3.chunk_start_offset + c3.chunk_length - k] ^= 0xFF
    # and overwrite the record header of chunk 6 with garbage
    c6 = chunks[6]
    data[c6.chunk_start_offset: c6.chunk_start_offset + 16] = b"\xee" * 16
    mcap.write_bytes(bytes(data))
    report = recover_bag(bag)
    (f,) = report.files
    assert f.status == "repaired" and f.corrupt_chunks == 2, report.format()
    lost = _chunk_messages(bytes(data), c3) + _chunk_messages(bytes(data), c6)
    assert report.message_count == 4000 - lost
    info = bag_info(bag)
    assert info["problems"] == [] and info["message_count"] == 4000 - lost


def test_not_a_bag_and_empty_files(tmp_path):
    with pytest.raises(RecoveryError, match="does not exist"):
        recover_bag(tmp_path / "nope")
    empty_dir = tmp_path / "empty_dir"
    empty_dir.mkdir()
    with pytest.raises(RecoveryError, match="no .mcap file"):
        recover_bag(empty_dir)
    zero = tmp_path / "zero"
    zero.mkdir()
    (zero / "zero_0.mcap").write_bytes(b"")
    with pytest.raises(RecoveryError, match="empty file"):
        recover_bag(zero)
    text = tmp_path / "text"
    text.mkdir()
    (text / "text_0.mcap").write_bytes(b"this is not an mcap file at all")
    with pytest.raises(RecoveryError, match="not an MCAP file"):
        recover_bag(text)


def test_refuses_while_the_writer_is_alive(tmp_path):
    bag = tmp_path / "live"
    writer = _write(bag, 10, close=False)
    doc = yaml.safe_load((bag / IN_PROGRESS_FILE).read_text())
    doc["pid"] = os.getppid()  # a live process other than this one
    (bag / IN_PROGRESS_FILE).write_text(yaml.safe_dump(doc))
    with pytest.raises(RecoveryError, match="still being recorded"):
        recover_bag(bag)
    writer.flush()
    report = recover_bag(bag, force=True, keep_original=False)
    assert report.message_count == 10
    writer._files[-1].stream.close()  # the abandoned writer


def test_inconsistent_metadata_is_detected_and_rebuilt(tmp_path):
    bag = tmp_path / "m"
    _write(bag, 100, custom_data={"k": "v"})
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    info = doc["rosbag2_bagfile_information"]
    info["topics_with_message_count"][0]["message_count"] = 7
    info["message_count"] = 93
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))
    problems = bag_info(bag)["problems"]
    assert any("metadata.yaml says 7" in p for p in problems), problems
    report = recover_bag(bag)
    assert report.metadata_action == "rewritten"
    assert any("93" in c for c in report.metadata_changes)
    assert bag_info(bag)["problems"] == []
    assert bag_summary(bag)["custom_data"] == {"k": "v"}  # from the old metadata.yaml
    assert (bag / "metadata.yaml.orig").is_file()
    # malformed YAML: rebuilt from the files as well
    meta.write_text("rosbag2_bagfile_information: [unterminated")
    with pytest.raises(BagReadError, match="cannot read"):
        bag_summary(bag)
    assert recover_bag(bag).metadata_action == "rewritten"
    assert bag_summary(bag)["message_count"] == 100


# ----------------------------------------------------------------------------- split
def test_split_by_size_and_duration(tmp_path):
    by_size = _write(tmp_path / "s", 5000, chunk_size_bytes=4096, max_file_size_bytes=20_000)
    assert len(by_size.storage_paths) >= 4
    summary = bag_summary(tmp_path / "s")
    assert [f["path"] for f in summary["files"]] == [p.name for p in by_size.storage_paths]
    assert sum(f["message_count"] for f in summary["files"]) == 5000
    assert all(p.stat().st_size < 20_000 + 8 * 1024 for p in by_size.storage_paths)
    assert _values(tmp_path / "s") == [101_325.0 + i for i in range(5000) if i % 4]
    assert bag_info(tmp_path / "s")["problems"] == []
    # every file reads alone (own schemas and channels); sequence numbers continue
    from mcap.reader import make_reader
    seqs = []
    for p in by_size.storage_paths:
        with open(p, "rb") as handle:
            seqs += [m.sequence for _, c, m in make_reader(handle).iter_messages()
                     if c.topic == "/q"]
    assert seqs == list(range(1, 1251))

    by_time = _write(tmp_path / "t", 1000, max_file_duration_s=0.25)  # 1 ms apart
    files = bag_summary(tmp_path / "t")["files"]
    assert [f["message_count"] for f in files] == [250, 250, 250, 250]
    assert [p.name for p in by_time.storage_paths] == [f"t_{i}.mcap" for i in range(4)]


# ----------------------------------------------------------------------------- failures
class _Budget:
    left = 1 << 60


class _FullDisk(writer_mod._UnbufferedStream):
    """Like the real stream, but the 'disk' holds only _Budget.left more bytes."""

    def write(self, data):
        view = memoryview(data)
        if len(view) > _Budget.left:
            part = view[: _Budget.left]
            super().write(part)  # a partial write, as a full disk does
            _Budget.left = 0
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        _Budget.left -= len(view)
        return super().write(view)


def test_disk_full_keeps_what_was_written_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(writer_mod, "_UnbufferedStream", _FullDisk)
    _Budget.left = 1 << 60
    bag = tmp_path / "full"
    writer = BagWriter(bag, chunk_size_bytes=4096, flush_interval_s=None)
    writer.add_topic("/p", TYPE)
    i = 0
    for i in range(2000):
        writer.write("/p", _payload(i), T0 + i)
    writer.flush()
    _Budget.left = 10_000  # the disk fills up
    dropped = 0
    failed_at = None
    for i in range(2000, 6000):
        try:
            writer.write("/p", _payload(i), T0 + i)
        except BagStorageError as exc:
            failed_at = failed_at or i
            assert exc.errno == errno.ENOSPC and "before is on disk" in str(exc)
            dropped += 1
    assert failed_at is not None and writer.failed is not None
    assert dropped == 6000 - failed_at  # every later message is refused, not half-written
    with pytest.raises(BagStorageError):
        writer.flush()
    # space is freed: a new file of the same bag continues the recording
    _Budget.left = 1 << 60
    writer.split()
    assert writer.failed is None and writer.storage_path.name == "full_1.mcap"
    for i in range(6000, 6100):
        writer.write("/p", _payload(i), T0 + i)
    writer.close()
    assert writer.broken_files == [bag / "full_0.mcap"]
    values = _values(bag)
    # all of the first 2000 (flushed before), some written before the disk filled up,
    # the 100 after the recovery; nothing twice, in order
    assert values[:2000] == [101_325.0 + k for k in range(2000)]
    assert values[-100:] == [101_325.0 + k for k in range(6000, 6100)]
    assert len(values) < 2000 + (failed_at - 2000) + 100 + 1
    assert values == sorted(values)
    assert bag_info(bag)["problems"] == []
    assert not (bag / IN_PROGRESS_FILE).exists()


def test_unwritable_directory(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(BagStorageError, match="cannot create bag directory"):
        BagWriter(blocker / "bag")


def test_raw_bag_access(tmp_path):
    bag = tmp_path / "raw"
    _write(bag, 50)
    with open_bag(bag) as b:
        assert set(b.topics) == {"/p", "/q"} and b.topics["/p"]["count"] == 37
        got = list(b.messages(["/q"], start_ns=T0 + 10 * 1_000_000,
                              stop_ns=T0 + 30 * 1_000_000))
        assert [m.log_time_ns for m in got] == [T0 + i * 1_000_000 for i in (12, 16, 20, 24,
                                                                              28)]
        assert deserialize_message(got[0].data, FluidPressure).fluid_pressure == 101_337.0
        assert b.deserialize(got[0].data, TYPE).fluid_pressure == 101_337.0
        with pytest.raises(BagReadError, match="no topic"):
            list(b.messages(["/nope"]))
