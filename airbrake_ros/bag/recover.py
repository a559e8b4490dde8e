"""Turn a bag that was not closed (recorder killed, disk full) into a closed, indexed one.

A recorder killed with SIGKILL leaves its last MCAP file without summary, indexes and
footer, possibly ending in the middle of a record, and no ``metadata.yaml``. mcap's seeking
reader and ``rosbags`` refuse such a file; the Python ``mcap`` package has no ``recover``
command. This module reads every MCAP file of a bag directory record by record, keeps
every intact record (a chunk counts when it decompresses and its CRC matches; a damaged
chunk in the middle is skipped and scanning resumes at the next valid chunk), rewrites
each damaged file into a complete MCAP file (same schemas, channels, log and publish times
and sequence numbers) and writes a ``metadata.yaml`` that agrees with the files, so that
``rosbags`` and the ROS 2 bag tools read the result.

``custom_data`` and ``ros_distro`` come from ``recording_in_progress.yaml`` (left by
:class:`~airbrake_ros.bag.writer.BagWriter` until it closes), else from an existing
``metadata.yaml`` or the files' ``rosbag2`` metadata record.

Public API: :func:`recover_bag` (-> :class:`RecoveryReport`), :func:`scan_mcap`
(-> :class:`FileScan`), :class:`RecoveryError`.
"""

from __future__ import annotations

import io
import mmap
import os
import socket
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Chunk, Header, Metadata, Schema
from mcap.writer import CompressionType, IndexType, Writer

from airbrake_ros.system.atomic_file import write_text_atomically

from . import layout
from .layout import DEFAULT_CHUNK_SIZE, EMPTY_START_NS, IN_PROGRESS_FILE, bag_files
from .qos import parse_qos_profiles

__all__ = ["FileScan", "RecoveryError", "RecoveryReport", "recover_bag", "scan_mcap"]

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 0x09, 0x0C, 0x0F
_MAX_OPCODE = 0x0F
_RECORD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, len(compression)
_COMPRESSIONS = {"": CompressionType.NONE, "zstd": CompressionType.ZSTD,
                 "lz4": CompressionType.LZ4}


class RecoveryError(RuntimeError):
    """The bag cannot be recovered (nothing readable, conflicting files, in use)."""


@dataclass
class FileScan:
    """What one MCAP file holds, as found by reading it record by record."""

    path: str
    size_bytes: int = 0
    is_mcap: bool = False
    complete: bool = False          # footer and closing magic found, nothing damaged
    profile: str = ""
    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    channel_counts: dict[int, int] = field(default_factory=dict)
    message_count: int = 0
    start_ns: int = EMPTY_START_NS
    end_ns: int = 0
    intact_bytes: int = 0           # end of the last intact record
    corrupt_chunks: int = 0         # chunks skipped (bad CRC, cannot decompress, garbage)
    orphan_messages: int = 0        # messages of a channel whose definition was lost
    compression: str = ""
    metadata: list[Metadata] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)

    @property
    def dropped_bytes(self) -> int:
        return max(0, self.size_bytes - self.intact_bytes) if not self.complete else 0

    @property
    def topic_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for cid, channel in self.channels.items():
            out[channel.topic] = out.get(channel.topic, 0) + self.channel_counts.get(cid, 0)
        return out


@dataclass
class FileReport:
    name: str
    status: str        # intact | repaired | unreadable
    messages: int
    size_bytes: int
    dropped_bytes: int = 0
    corrupt_chunks: int = 0
    orphan_messages: int = 0
    backup: str = ""
    detail: str = ""


@dataclass
class RecoveryReport:
    path: str
    files: list[FileReport]
    message_count: int
    counts: dict[str, int]
    metadata_action: str          # written | rewritten | unchanged
    metadata_changes: list[str] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return self.metadata_action != "unchanged" or any(
            f.status != "intact" for f in self.files)

    def format(self) -> str:
        lines = [f"bag {self.path}:"]
        for f in self.files:
            extra = []
            if f.dropped_bytes:
                extra.append(f"{f.dropped_bytes} bytes of an unfinished record dropped")
            if f.corrupt_chunks:
                extra.append(f"{f.corrupt_chunks} damaged chunk(s) skipped")
            if f.orphan_messages:
                extra.append(f"{f.orphan_messages} messages without channel dropped")
            if f.backup:
                extra.append(f"original kept as {f.backup}")
            if f.detail:
                extra.append(f.detail)
            lines.append(f"  {f.name}: {f.status}, {f.messages} messages"
                         + (f" ({'; '.join(extra)})" if extra else ""))
        lines.append(f"  metadata.yaml: {self.metadata_action}"
                     + (f" ({'; '.join(self.metadata_changes)})"
                        if self.metadata_changes else ""))
        lines.append(f"  {self.message_count} messages on {len(self.counts)} topics")
        return "\n".join(lines)


# --------------------------------------------------------------------------- scanning
def _read(record_cls, body: bytes):
    return record_cls.read(ReadDataStream(io.BytesIO(body)))


def _chunk_records(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard  # what mcap itself uses

        data = zstandard.decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise McapError(f"unknown chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise McapError("chunk decompresses to the wrong size")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise McapError("chunk CRC mismatch")
    return data


def _parse_chunk(body: bytes) -> Chunk:
    if len(body) < _CHUNK_HEAD.size:
        raise McapError("short chunk")
    _s, _e, usize, _crc, clen = _CHUNK_HEAD.unpack_from(body, 0)
    if clen > 16 or usize > 1 << 34:
        raise McapError("implausible chunk header")
    chunk = _read(Chunk, body)
    if chunk.compression not in _COMPRESSIONS:
        raise McapError(f"unknown chunk compression {chunk.compression!r}")
    return chunk


def _plausible_chunk_at(buf, pos: int, size: int) -> bool:
    if pos + 9 + _CHUNK_HEAD.size > size or buf[pos] != _OP_CHUNK:
        return False
    (length,) = struct.unpack_from("<Q", buf, pos + 1)
    if pos + 9 + length > size:
        return False
    _s, _e, usize, _crc, clen = _CHUNK_HEAD.unpack_from(buf, pos + 9)
    if clen > 16 or usize > 1 << 34 or _s > _e:
        return False
    try:
        _chunk_records(_parse_chunk(bytes(buf[pos + 9: pos + 9 + length])))
    except Exception:  # noqa: BLE001 - any failure: not a chunk here
        return False
    return True


def _resync(buf, start: int, size: int) -> int | None:
    """Offset of the next intact chunk record at or after ``start``, if any."""
    pos = start
    while True:
        pos = buf.find(bytes([_OP_CHUNK]), pos, size)
        if pos < 0:
            return None
        if _plausible_chunk_at(buf, pos, size):
            return pos
        pos += 1


Sink = Callable[[str, Any], None]


def scan_mcap(path: str | os.PathLike[str], sink: Sink | None = None) -> FileScan:
    """Read ``path`` record by record and keep everything intact.

    ``sink(kind, record)`` (kinds ``schema``, ``channel``, ``message`` (a tuple
    ``(channel_id, sequence, log_time, publish_time, data)``), ``metadata``, ``attachment``)
    receives each intact record in file order, e.g. to write a repaired copy.
    """
    path = Path(path)
    scan = FileScan(path=str(path))
    try:
        size = path.stat().st_size
    except OSError as exc:
        scan.problems.append(f"cannot read: {exc.strerror or exc}")
        return scan
    scan.size_bytes = size
    if size < len(MAGIC):
        scan.problems.append("empty file" if size == 0 else "too short for an MCAP file")
        return scan
    with open(path, "rb") as handle:
        buf = mmap.mmap(handle.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            _scan_buffer(buf, size, scan, sink)
        finally:
            buf.close()
    return scan


def _scan_buffer(buf, size: int, scan: FileScan, sink: Sink | None) -> None:
    if buf[: len(MAGIC)] != MAGIC:
        scan.problems.append("not an MCAP file (no MCAP magic at the start)")
        return
    scan.is_mcap = True
    _Scanner(buf, size, scan, sink).run(len(MAGIC))


class _Scanner:
    """Reads the records of an MCAP file from ``start`` on, into a :class:`FileScan`.

    A record that cannot be framed (garbage, or a length beyond the end) or parsed is
    skipped up to the next intact chunk (:func:`_resync`); everything else is kept.
    """

    def __init__(self, buf, size: int, scan: FileScan, sink: Sink | None):
        self.buf, self.size, self.scan, self.sink = buf, size, scan, sink
        self.footer = False
        self.compressions: set[str] = set()
        self._handlers = {_OP_CHUNK: self._chunk, _OP_MESSAGE: self._message,
                          _OP_SCHEMA: self._schema, _OP_CHANNEL: self._channel,
                          _OP_HEADER: self._header, _OP_METADATA: self._metadata,
                          _OP_ATTACHMENT: self._attachment}

    def run(self, start: int) -> None:
        self.scan.intact_bytes = start
        pos: int | None = start
        while pos is not None and pos < self.size:
            pos = self._step(pos)
        self._conclude()

    # --- framing
    def _step(self, pos: int) -> int | None:
        """Read the record at ``pos``; where to go on (None: stop)."""
        scan = self.scan
        if pos + 9 > self.size:
            scan.problems.append(f"ends inside a record header at byte {pos}")
            return None
        opcode, length = _RECORD.unpack_from(self.buf, pos)
        end = pos + 9 + length
        if opcode == 0 or opcode > _MAX_OPCODE or end > self.size:
            return self._skip_unframed(pos, opcode, end)
        if opcode == _OP_FOOTER:
            self._footer(end)
            return None
        handler = self._handlers.get(opcode)
        # indexes, statistics, summary offsets, data end: rebuilt by the writer
        if handler is not None:
            try:
                handler(self.buf[pos + 9: end], pos)
            except Exception as exc:  # noqa: BLE001 - a record that does not parse
                scan.problems.append(f"unreadable record (opcode {opcode:#04x}) at byte "
                                     f"{pos}: {exc}")
                return _resync(self.buf, end, self.size)
        scan.intact_bytes = end
        return end

    def _skip_unframed(self, pos: int, opcode: int, end: int) -> int | None:
        if end > self.size and 0 < opcode <= _MAX_OPCODE:
            what = f"ends inside a record (opcode {opcode:#04x}) at byte {pos}"
        else:
            what = f"garbage at byte {pos}"
        nxt = _resync(self.buf, pos + 1, self.size)
        if nxt is None:
            self.scan.problems.append(what)
            return None
        self.scan.problems.append(what + f"; resumed at the chunk at byte {nxt}")
        self.scan.corrupt_chunks += 1
        return nxt

    def _footer(self, end: int) -> None:
        self.footer = end + len(MAGIC) <= self.size and \
            self.buf[end: end + len(MAGIC)] == MAGIC
        if not self.footer:
            self.scan.problems.append("footer without closing magic")
        self.scan.intact_bytes = end + (len(MAGIC) if self.footer else 0)

    def _conclude(self) -> None:
        scan = self.scan
        if not self.footer and not any(p.startswith("ends inside") for p in scan.problems):
            if scan.intact_bytes >= self.size:
                scan.problems.append("ends without summary and footer (writer did not "
                                     "finish)")
        scan.complete = self.footer and scan.corrupt_chunks == 0 and \
            scan.orphan_messages == 0 and not scan.problems
        compressions = self.compressions
        scan.compression = "zstd" if "zstd" in compressions else (
            "lz4" if "lz4" in compressions else ("" if compressions else "zstd"))

    # --- records
    def _chunk(self, body, pos: int) -> None:
        try:
            chunk = _parse_chunk(body)
            records = _chunk_records(chunk)
        except Exception as exc:  # noqa: BLE001
            self.scan.corrupt_chunks += 1
            self.scan.problems.append(f"damaged chunk at byte {pos} skipped ({exc})")
            return
        self.compressions.add(chunk.compression)
        self._walk_chunk(records)

    def _walk_chunk(self, data: bytes) -> None:
        pos, size = 0, len(data)
        while pos + 9 <= size:
            opcode, length = _RECORD.unpack_from(data, pos)
            start, end = pos + 9, pos + 9 + length
            if end > size:
                self.scan.problems.append("a chunk's records overrun the chunk")
                return
            if opcode == _OP_MESSAGE:
                self._add_message(data, start, length)
            elif opcode == _OP_SCHEMA:
                self._add_schema(_read(Schema, data[start:end]))
            elif opcode == _OP_CHANNEL:
                self._add_channel(_read(Channel, data[start:end]))
            pos = end

    def _message(self, body, _pos: int) -> None:
        self._add_message(body, 0, len(body))

    def _schema(self, body, _pos: int) -> None:
        self._add_schema(_read(Schema, body))

    def _channel(self, body, _pos: int) -> None:
        self._add_channel(_read(Channel, body))

    def _header(self, body, _pos: int) -> None:
        header = _read(Header, body)
        self.scan.profile, self.scan.library = header.profile, header.library

    def _metadata(self, body, _pos: int) -> None:
        record = _read(Metadata, body)
        self.scan.metadata.append(record)
        if self.sink:
            self.sink("metadata", record)

    def _attachment(self, body, _pos: int) -> None:
        if self.sink:
            self.sink("attachment", _read(Attachment, body))

    def _add_schema(self, schema: Schema) -> None:
        if schema.id not in self.scan.schemas:
            self.scan.schemas[schema.id] = schema
            if self.sink:
                self.sink("schema", schema)

    def _add_channel(self, channel: Channel) -> None:
        scan = self.scan
        if channel.id not in scan.channels:
            scan.channels[channel.id] = channel
            scan.channel_counts.setdefault(channel.id, 0)
            if self.sink:
                self.sink("channel", channel)

    def _add_message(self, body, offset: int, length: int) -> None:
        scan = self.scan
        cid, seq, log_time, pub_time = _MESSAGE_HEAD.unpack_from(body, offset)
        if cid not in scan.channels:
            scan.orphan_messages += 1
            return
        scan.channel_counts[cid] += 1
        scan.message_count += 1
        if log_time < scan.start_ns:
            scan.start_ns = log_time
        if log_time > scan.end_ns:
            scan.end_ns = log_time
        if self.sink:
            self.sink("message", (cid, seq, log_time, pub_time,
                                  bytes(body[offset + _MESSAGE_HEAD.size: offset + length])))


# --------------------------------------------------------------------------- repairing
class _Rewriter:
    """Sink that writes the intact records of a file into a new, complete MCAP file."""

    def __init__(self, path: Path, compression: str, profile: str, library: str):
        self._handle = open(path, "xb")  # noqa: SIM115 - closed in finish()
        self._writer = Writer(self._handle, chunk_size=DEFAULT_CHUNK_SIZE,
                              compression=_COMPRESSIONS.get(compression, CompressionType.ZSTD),
                              index_types=IndexType.ALL)
        self._writer.start(profile=profile or layout.PROFILE, library=library or layout.LIBRARY)
        self._schemas: dict[int, int] = {}
        self._channels: dict[int, int] = {}

    def __call__(self, kind: str, record: Any) -> None:
        w = self._writer
        if kind == "schema":
            self._schemas[record.id] = w.register_schema(record.name, record.encoding,
                                                         record.data)
        elif kind == "channel":
            schema = self._schemas.get(record.schema_id, 0) if record.schema_id else 0
            self._channels[record.id] = w.register_channel(
                record.topic, record.message_encoding, schema, dict(record.metadata))
        elif kind == "message":
            cid, seq, log_time, pub_time, data = record
            w.add_message(self._channels[cid], log_time, data, pub_time, seq)
        elif kind == "metadata":
            if record.name != "rosbag2":  # rewritten with the new metadata below
                w.add_metadata(record.name, dict(record.metadata))
        elif kind == "attachment":
            w.add_attachment(record.create_time, record.log_time, record.name,
                             record.media_type, record.data)

    def finish(self, rosbag2_metadata: dict[str, str] | None) -> None:
        try:
            if rosbag2_metadata is not None:
                self._writer.add_metadata("rosbag2", rosbag2_metadata)
            self._writer.finish()
            self._handle.flush()
            os.fsync(self._handle.fileno())
        finally:
            self._handle.close()

    def abort(self) -> None:
        try:
            self._handle.close()
        except OSError:
            pass


def _load_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return None


def _writer_alive(info: dict) -> int | None:
    pid = info.get("pid")
    if not isinstance(pid, int) or pid <= 0 or info.get("host") != socket.gethostname():
        return None
    if pid == os.getpid():
        return None
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        return pid
    try:  # a zombie is not writing
        with open(f"/proc/{pid}/stat", encoding="ascii") as handle:
            if handle.read().rsplit(")", 1)[1].split()[0] == "Z":
                return None
    except (OSError, IndexError):
        pass
    return pid


def _topic_entry(channel: Channel, schema: Schema | None, count: int) -> dict[str, Any]:
    try:
        qos = parse_qos_profiles(channel.metadata.get("offered_qos_profiles", ""))
    except (ValueError, TypeError):
        qos = []
    return layout.topic_entry(channel.topic, schema.name if schema is not None else "", qos,
                              channel.metadata.get("topic_type_hash", ""), count,
                              serialization_format=channel.message_encoding or "cdr")


def _build_metadata(scans: list[tuple[str, FileScan]], custom_data: dict | None,
                    ros_distro: str) -> dict[str, Any]:
    topics: dict[str, dict[str, Any]] = {}
    files = []
    total, start, end = 0, EMPTY_START_NS, 0
    for name, scan in scans:
        for cid, channel in scan.channels.items():
            schema = scan.schemas.get(channel.schema_id)
            count = scan.channel_counts.get(cid, 0)
            entry = topics.get(channel.topic)
            if entry is None:
                topics[channel.topic] = _topic_entry(channel, schema, count)
                continue
            meta = entry["topic_metadata"]
            if schema is not None and meta["type"] and schema.name != meta["type"]:
                raise RecoveryError(
                    f"topic {channel.topic!r} has type {meta['type']} in one file and "
                    f"{schema.name} in {name}: not one bag")
            entry["message_count"] += count
        n = scan.message_count
        total += n
        if n:
            start, end = min(start, scan.start_ns), max(end, scan.end_ns)
        files.append(layout.file_entry(name, n, scan.start_ns, scan.end_ns))
    return layout.bagfile_information(
        message_count=total, start_ns=start, end_ns=end, topics=list(topics.values()),
        files=files, custom_data=custom_data, ros_distro=ros_distro)


def _differences(old: Any, new: dict[str, Any]) -> list[str]:
    """Why an existing metadata.yaml does not describe the files (empty: it does)."""
    if not isinstance(old, dict) or not isinstance(old.get("rosbag2_bagfile_information"),
                                                   dict):
        return ["not a rosbag2 metadata.yaml"]
    info = old["rosbag2_bagfile_information"]
    out = []
    for key in ("message_count", "relative_file_paths", "starting_time", "duration",
                "storage_identifier"):
        if info.get(key) != new[key]:
            out.append(f"{key} {info.get(key)!r} -> {new[key]!r}")
    try:
        old_topics = {t["topic_metadata"]["name"]: t for t in
                      info.get("topics_with_message_count") or []}
    except (KeyError, TypeError):
        return out + ["malformed topics_with_message_count"]
    new_topics = {t["topic_metadata"]["name"]: t for t in new["topics_with_message_count"]}
    for name in sorted(set(old_topics) | set(new_topics)):
        a, b = old_topics.get(name), new_topics.get(name)
        if a is None or b is None:
            out.append(f"topic {name} {'missing from' if a is None else 'not in'} the files"
                       if b is None else f"topic {name} missing from metadata.yaml")
            continue
        if a.get("message_count") != b["message_count"]:
            out.append(f"{name}: {a.get('message_count')} -> {b['message_count']} messages")
        am, bm = a.get("topic_metadata", {}), b["topic_metadata"]
        if am.get("type") != bm["type"]:
            out.append(f"{name}: type {am.get('type')} -> {bm['type']}")
        try:
            if parse_qos_profiles(am.get("offered_qos_profiles")) != \
                    bm["offered_qos_profiles"]:
                out.append(f"{name}: offered_qos_profiles differ from the MCAP channel")
        except (ValueError, TypeError):
            out.append(f"{name}: malformed offered_qos_profiles")
    return out


def recover_bag(directory: str | os.PathLike[str], *, keep_original: bool = True,
                force: bool = False, custom_data: dict[str, str] | None = None,
                ros_distro: str | None = None, rebuild_metadata: bool = False,
                log: Callable[[str], None] | None = None) -> RecoveryReport:
    """Repair every damaged MCAP file of ``directory`` and make ``metadata.yaml`` agree.

    Args:
        directory: the bag directory.
        keep_original: keep each damaged file as ``<name>.orig`` (else it is deleted once
            its repaired copy is complete).
        force: recover even though ``recording_in_progress.yaml`` names a live process.
        custom_data, ros_distro: override what is found in the directory.
        rebuild_metadata: rewrite ``metadata.yaml`` even when it agrees with the files.

    Raises:
        RecoveryError: not a directory, no MCAP data at all, a recorder still writing,
            files that contradict each other.
        OSError: the repaired files or ``metadata.yaml`` cannot be written.
    """
    path = _bag_directory(directory)
    progress = _in_progress(path, force)
    files = bag_files(path)
    if not files:
        raise RecoveryError(f"bag {str(path)!r} holds no .mcap file")
    meta_path = path / layout.METADATA_FILE
    meta_existed = meta_path.exists()
    old_meta = _load_yaml(meta_path) if meta_existed else None
    old_info = (old_meta or {}).get("rosbag2_bagfile_information") \
        if isinstance(old_meta, dict) else None
    old_info = old_info if isinstance(old_info, dict) else {}

    reports, kept, rosbag2_records = _recover_files(files, keep_original, log)
    if not kept:
        raise RecoveryError(
            f"bag {str(path)!r}: no MCAP data to recover ("
            + "; ".join(f"{r.name}: {r.detail}" for r in reports) + ")")
    if custom_data is None:
        custom_data = next((s["custom_data"] for s in _sources(progress, old_info,
                                                                rosbag2_records)
                            if "custom_data" in s), None)
    if ros_distro is None:
        ros_distro = next((s["ros_distro"] for s in _sources(progress, old_info,
                                                              rosbag2_records)
                           if s.get("ros_distro")), None) \
            or os.environ.get("ROS_DISTRO") or "jazzy"
    info = _build_metadata(kept, custom_data if isinstance(custom_data, dict) else None,
                           str(ros_distro))
    rewrite = rebuild_metadata or any(r.status != "intact" for r in reports)
    action, changes = _write_metadata(meta_path, info, meta_existed, old_meta, rewrite)
    if progress or (path / IN_PROGRESS_FILE).exists():
        try:
            (path / IN_PROGRESS_FILE).unlink()
        except OSError:
            pass
    return RecoveryReport(str(path), reports, info["message_count"],
                          {t["topic_metadata"]["name"]: t["message_count"]
                           for t in info["topics_with_message_count"]},
                          action, changes)


def _bag_directory(directory: str | os.PathLike[str]) -> Path:
    path = Path(directory)
    if not path.exists():
        raise RecoveryError(f"bag {str(path)!r} does not exist")
    if not path.is_dir():
        raise RecoveryError(f"bag {str(path)!r} is not a directory (give the bag directory, "
                            "which holds the .mcap files)")
    return path


def _in_progress(path: Path, force: bool) -> dict:
    """What ``recording_in_progress.yaml`` says (or {}); refuses a bag still recorded."""
    progress = _load_yaml(path / IN_PROGRESS_FILE)
    progress = progress if isinstance(progress, dict) else {}
    alive = _writer_alive(progress)
    if alive is not None and not force:
        raise RecoveryError(
            f"bag {str(path)!r} is still being recorded by process {alive} (see "
            f"{IN_PROGRESS_FILE}); stop the recorder first (or force)")
    return progress


def _recover_files(files: list[Path], keep_original: bool, log: Callable[[str], None] | None
                   ) -> tuple[list[FileReport], list[tuple[str, FileScan]], list[Metadata]]:
    """Each file checked and repaired if need be: the reports, the scans of the files with
    data and the files' ``rosbag2`` metadata records."""
    reports: list[FileReport] = []
    kept: list[tuple[str, FileScan]] = []
    rosbag2_records: list[Metadata] = []
    for file in files:
        scan = scan_mcap(file)
        rosbag2_records += [m for m in scan.metadata if m.name == "rosbag2"]
        report = FileReport(file.name, "intact", scan.message_count, scan.size_bytes,
                            scan.dropped_bytes, scan.corrupt_chunks, scan.orphan_messages)
        reports.append(report)
        if not scan.is_mcap or (not scan.channels and scan.message_count == 0):
            _set_aside_unreadable(file, scan, report, log)
            continue
        if not scan.complete:
            if log:
                log(f"{file.name}: {'; '.join(scan.problems)}: rewriting")
            report.detail = "; ".join(scan.problems)
            scan = _repair(file, scan, keep_original, report)
            report.status = "repaired"
            report.messages = scan.message_count
        kept.append((file.name, scan))
    return reports, kept, rosbag2_records


def _set_aside_unreadable(file: Path, scan: FileScan, report: FileReport,
                          log: Callable[[str], None] | None) -> None:
    report.status = "unreadable"
    report.detail = "; ".join(scan.problems) or "no channels and no messages"
    if scan.is_mcap or scan.size_bytes == 0:
        backup = file.with_name(file.name + ".orig")
        os.replace(file, backup)
        report.backup = backup.name
    if log:
        log(f"{file.name}: nothing to recover ({report.detail})")


def _sources(progress: dict, old_info: dict, records: list[Metadata]):
    """Where ``custom_data`` and ``ros_distro`` are looked up, in order: the in-progress
    file, the old ``metadata.yaml``, the last readable ``rosbag2`` record of the files
    (parsed only when asked for)."""
    yield progress
    yield old_info
    for record in reversed(records):
        doc = yaml.safe_load(record.metadata.get("serialized_metadata", "") or "{}")
        if isinstance(doc, dict):
            yield doc
            return
    yield {}


def _write_metadata(meta_path: Path, info: dict[str, Any], existed: bool, old_meta: Any,
                    rewrite: bool) -> tuple[str, list[str]]:
    """Write ``metadata.yaml`` unless the existing one agrees (and no ``rewrite``); the
    action taken and why the old one differed. The old one is kept as ``.orig``."""
    if not existed:
        changes, action = [], "written"
    else:
        changes = _differences(old_meta, info) if old_meta is not None else [
            "the old one was not readable YAML"]
        action = "rewritten" if (changes or rewrite) else "unchanged"
    if action != "unchanged":
        if meta_path.exists():
            os.replace(meta_path, meta_path.with_name("metadata.yaml.orig"))
        write_text_atomically(meta_path, layout.metadata_text(info))
    return action, changes


def _repair(file: Path, scan: FileScan, keep_original: bool, report: FileReport) -> FileScan:
    tmp = file.with_name(file.name + ".recovering")
    if tmp.exists():
        tmp.unlink()
    rewriter = _Rewriter(tmp, scan.compression, scan.profile, scan.library)
    try:
        new_scan = scan_mcap(file, sink=rewriter)
        rewriter.finish(None)  # a stale 'rosbag2' record is dropped: metadata.yaml rules
    except BaseException:
        rewriter.abort()
        tmp.unlink(missing_ok=True)
        raise
    if keep_original:
        backup = file.with_name(file.name + ".orig")
        os.replace(file, backup)
        report.backup = backup.name
    os.replace(tmp, file)
    check = scan_mcap(file)
    if not check.complete or check.message_count != new_scan.message_count:
        raise RecoveryError(f"{file}: the repaired file does not read back "
                            f"({'; '.join(check.problems)})")
    report.dropped_bytes = new_scan.dropped_bytes
    report.corrupt_chunks = new_scan.corrupt_chunks
    report.orphan_messages = new_scan.orphan_messages
    return check
