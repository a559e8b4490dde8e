"""A rosbag2-compatible MCAP bag writer that needs neither rosbag2 nor a ROS graph.

A bag is a directory ``<dir>/`` holding ``<dirname>_0.mcap`` (and ``<dirname>_1.mcap``, ...
when split) and ``metadata.yaml``, the layout of ``ros2 bag record -s mcap`` on ROS 2 Jazzy:

* MCAP profile ``ros2``; one schema per message type (encoding ``ros2msg``, data the
  ``.msg`` text with its dependencies, see :mod:`airbrake_ros.bag.msgdef`); one channel per
  topic (message encoding ``cdr``, channel metadata ``offered_qos_profiles`` (YAML text)
  and ``topic_type_hash``); payloads are CDR bytes exactly as ``rclpy.serialization.
  serialize_message`` makes them or a ``raw=True`` subscription delivers them. Every file
  of a split bag carries every schema and channel, so each file reads on its own.
* ``metadata.yaml`` version 9 (what rosbag2 on Jazzy writes, the newest that ``rosbags``
  reads), written when the bag is closed; the same text is stored in the MCAP file as a
  metadata record ``rosbag2`` / ``serialized_metadata``, as rosbag2 does.

Splitting: ``max_file_size_bytes`` starts a new file once the current one has reached that
size (checked before each message, so a file exceeds it by at most one chunk);
``max_file_duration_s`` once a message's log time is that far from the file's first
message (rosbag2's ``max_bag_size`` / ``max_bag_duration``).

Crash behaviour: messages are grouped into small zstd-compressed chunks (64 KiB by default)
and every finished chunk goes straight to the kernel (the file is unbuffered), so a killed
process loses at most the chunk in progress. The chunk in progress is also closed at least
every ``flush_interval_s`` (checked on each write, so slow topics do not sit in memory for
minutes) and on :meth:`BagWriter.flush` (call it from a timer to bound the loss in time). After a
crash the MCAP file lacks its summary and ``metadata.yaml`` is missing; the bag directory
still holds ``recording_in_progress.yaml`` (custom data, writer settings, pid), which
``airbrake bag recover`` (:mod:`airbrake_ros.bag.recover`) uses to rebuild a closed,
indexed bag from every intact record.

Storage failures (disk full, permission, I/O error) raise :class:`BagStorageError` (an
``OSError``); what was on disk before stays there. The writer then refuses further
messages for the broken file until :meth:`BagWriter.split` opens a new file (a recorder
retries that periodically); :meth:`BagWriter.close` repairs broken files with the
recovery code, so the bag closes readable with everything that reached the disk.

Not thread-safe: call ``write`` from one thread at a time (or hold a lock around it).
"""

from __future__ import annotations

import datetime
import os
import socket
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, IndexType, Writer

from airbrake_ros.system.atomic_file import write_text_atomically

from . import layout
from . import qos as qos_mod
from .layout import DEFAULT_CHUNK_SIZE, EMPTY_START_NS, IN_PROGRESS_FILE, storage_file_name
from .msgdef import message_definition, normalize_type_name, type_description_hash
from .recover import RecoveryError, recover_bag

__all__ = [
    "BagExistsError",
    "BagStorageError",
    "BagWriter",
    "BagWriterError",
    "verified_type_hash",
]


class BagWriterError(RuntimeError):
    """Misuse of a :class:`BagWriter` (unknown topic, closed bag, duplicate topic...)."""


class BagExistsError(FileExistsError):
    """The target directory already holds files: bags are never overwritten."""


class BagStorageError(OSError):
    """Writing the bag to storage failed (disk full, permission, I/O error).

    ``errno``/``strerror`` are those of the underlying ``OSError``; ``path`` is the file.
    Everything written before the failure is still on disk.
    """

    def __init__(self, message: str, cause: OSError | None = None, path: str = ""):
        super().__init__(cause.errno if cause is not None else None, message)
        self.message = message
        self.cause = cause
        self.path = path

    def __str__(self) -> str:
        return self.message


def verified_type_hash(type_name: str, definition: str) -> str:
    """The rosidl ``RIHS01_`` hash of ``type_name`` if ``rosbags`` computes the same hash
    from ``definition``; ``''`` otherwise.

    ``rosbags`` checks ``type_description_hash`` against its own computation and refuses
    the whole bag on a mismatch; its hash differs from rosidl's for some definitions (e.g.
    ``char`` fields), so a hash is only stored when both agree. rosbag2 accepts ``''``.
    """
    expected = type_description_hash(type_name)
    if not expected:
        return ""
    try:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(definition, type_name))
        return expected if store.hash_rihs01(type_name) == expected else ""
    except Exception:  # noqa: BLE001 - any failure just means "do not store a hash"
        return ""


class _UnbufferedStream:
    """File wrapper for mcap's Writer: every write goes to the kernel at once.

    mcap's Writer wraps raw files in a BufferedWriter, which would keep finished chunks in
    user space; this wrapper is not a RawIOBase, so it is used as is. The Writer only
    writes at chunk boundaries, so the cost is a few system calls per chunk. ``written``
    counts the bytes handed to the kernel (the file size, without a system call).
    """

    __slots__ = ("_file", "written")

    def __init__(self, file: Any) -> None:
        self._file = file
        self.written = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        total = len(view)
        while view:
            written = self._file.write(view)
            if written is None:  # pragma: no cover - only for non-blocking files
                continue
            self.written += written
            view = view[written:]
        return total

    def tell(self) -> int:
        return self.written

    def flush(self) -> None:
        pass

    def fsync(self) -> None:
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


class _Topic:
    __slots__ = (
        "channel_id", "count", "definition", "name", "qos", "qos_text", "type_hash",
        "type_name",
    )

    def __init__(self, name: str, type_name: str, qos: list, qos_text: str,
                 type_hash: str, definition: str) -> None:
        self.name = name
        self.type_name = type_name
        self.channel_id = 0  # in the current file
        self.qos = qos
        self.qos_text = qos_text
        self.type_hash = type_hash
        self.definition = definition
        self.count = 0


class _File:
    """One MCAP file of the bag and what was written into it."""

    __slots__ = ("broken", "count", "end", "mcap", "path", "schemas", "start", "stream")

    def __init__(self, path: Path) -> None:
        self.path = path
        self.stream: _UnbufferedStream | None = None
        self.mcap: Writer | None = None
        self.schemas: dict[str, int] = {}
        self.start = EMPTY_START_NS
        self.end = 0
        self.count = 0
        self.broken: OSError | None = None

    def info(self) -> dict[str, Any]:
        return layout.file_entry(self.path.name, self.count, self.start, self.end)


_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
    None: CompressionType.NONE,
}


class BagWriter:
    """Write a rosbag2 (Jazzy) MCAP bag from pre-serialised CDR messages.

    Args:
        directory: bag directory to create. It must not exist or be empty.
        compression: MCAP chunk compression, ``'zstd'`` (default), ``'lz4'`` or
            ``'none'``/``None``. This is MCAP-internal compression: rosbag2 sees
            ``compression_mode: ''`` and reads the file directly, as with
            ``ros2 bag record --storage-preset-profile zstd_fast``.
        chunk_size_bytes: uncompressed size at which a chunk is closed (default 64 KiB).
        storage_name: file name of the (first) MCAP file inside ``directory`` (default
            ``<dirname>_0.mcap``, as rosbag2 names it); ``.mcap`` is appended if missing.
            Further files of a split bag are ``<stem>_1.mcap``... (a stem ending in
            ``_0`` has that replaced: ``bag_0``, ``bag_1``, ...).
        flush_interval_s: close the chunk in progress at least this often, checked when a
            message is written (default 1 s; ``None`` to disable): bounds what a crash loses
            on slow topics.
        custom_data: string key/values for ``custom_data`` in ``metadata.yaml``.
        ros_distro: ``ros_distro`` in ``metadata.yaml`` (default ``'jazzy'``).
        fsync: also ``fsync`` the file at every chunk flush and at close (slower; only
            needed against power loss, not against a process crash).
        max_file_size_bytes: split into a new file once a file has this size (0: never).
        max_file_duration_s: split once a file spans this much log time (0: never).

    Raises:
        BagExistsError: ``directory`` exists and is not empty, or is a file.
        BagStorageError: the directory or the file cannot be created or written.
        ValueError: unknown compression or a bad size.
    """

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        compression: str | None = "zstd",
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE,
        storage_name: str | None = None,
        flush_interval_s: float | None = 1.0,
        custom_data: Mapping[str, str] | None = None,
        ros_distro: str = "jazzy",
        fsync: bool = False,
        max_file_size_bytes: int = 0,
        max_file_duration_s: float = 0.0,
    ) -> None:
        key = compression.lower() if isinstance(compression, str) else compression
        if key not in _COMPRESSION:
            raise ValueError(
                f"unknown compression {compression!r}: use 'zstd', 'lz4' or 'none'"
            )
        if not isinstance(chunk_size_bytes, int) or chunk_size_bytes < 1024:
            raise ValueError(
                f"chunk_size_bytes must be an integer >= 1024, got {chunk_size_bytes!r}"
            )
        if flush_interval_s is not None and not flush_interval_s > 0:
            raise ValueError(f"flush_interval_s must be > 0 or None, got {flush_interval_s!r}")
        if not isinstance(max_file_size_bytes, int) or max_file_size_bytes < 0:
            raise ValueError(
                f"max_file_size_bytes must be an integer >= 0, got {max_file_size_bytes!r}")
        if not max_file_duration_s >= 0:
            raise ValueError(f"max_file_duration_s must be >= 0, got {max_file_duration_s!r}")
        self._custom_data: dict[str, str] = {}
        for k, v in (custom_data or {}).items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise TypeError(
                    f"custom_data keys and values must be str, got {k!r}: {v!r}")
            self._custom_data[k] = v

        path = Path(directory)
        if path.exists():
            if not path.is_dir():
                raise BagExistsError(
                    f"cannot create bag {str(path)!r}: a file of that name exists"
                )
            if any(path.iterdir()):
                raise BagExistsError(
                    f"refusing to write bag into {str(path)!r}: the directory exists and is "
                    "not empty (bags are never overwritten; choose a new directory)"
                )
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagStorageError(
                f"cannot create bag directory {str(path)!r}: {exc.strerror or exc}", exc,
                str(path)) from None
        name = storage_name or f"{path.name}_0.mcap"
        if os.sep in name or (os.altsep and os.altsep in name):
            raise ValueError(f"storage_name must be a plain file name, got {storage_name!r}")
        if not name.endswith(".mcap"):
            name += ".mcap"
        stem = name[: -len(".mcap")]
        self._base = stem[:-2] if stem.endswith("_0") else stem

        self.path = path
        self.metadata_path = path / layout.METADATA_FILE
        self.in_progress_path = path / IN_PROGRESS_FILE
        self.compression = "" if _COMPRESSION[key] is CompressionType.NONE else str(key)
        self._compression = _COMPRESSION[key]
        self.chunk_size_bytes = chunk_size_bytes
        self.ros_distro = ros_distro
        self.max_file_size_bytes = max_file_size_bytes
        self.max_file_duration_s = float(max_file_duration_s)
        self._max_duration_ns = int(max_file_duration_s * 1e9)
        self._fsync = fsync
        self._flush_interval_ns = (
            None if flush_interval_s is None else int(flush_interval_s * 1e9)
        )
        self._topics: dict[str, _Topic] = {}
        self._files: list[_File] = []
        self._start = EMPTY_START_NS
        self._end = 0
        self._count = 0
        self._closed = False
        self._started_wall = datetime.datetime.now(datetime.timezone.utc).isoformat(
            timespec="seconds")
        self._write_in_progress_file()
        try:
            self._open_file(path / name)
        except BaseException:
            self._remove_in_progress_file()
            raise
        self._chunk_opened_ns = time.monotonic_ns()

    # ------------------------------------------------------------------ properties
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_count(self) -> int:
        return self._count

    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> type name, in the order the topics were added."""
        return {name: t.type_name for name, t in self._topics.items()}

    @property
    def storage_path(self) -> Path:
        """The MCAP file being written (the last one of a split bag)."""
        return self._files[-1].path

    @property
    def storage_paths(self) -> list[Path]:
        """Every MCAP file of the bag, in order."""
        return [f.path for f in self._files]

    @property
    def failed(self) -> OSError | None:
        """The storage error that broke the current file, or None while all is well."""
        return self._files[-1].broken

    @property
    def broken_files(self) -> list[Path]:
        """Files whose writing failed (repaired by :meth:`close`)."""
        return [f.path for f in self._files if f.broken is not None]

    def topic_message_count(self, topic: str) -> int:
        return self._topic(topic).count

    # ------------------------------------------------------------------ setup
    def set_custom_data(self, key: str, value: str) -> None:
        """Set a ``custom_data`` entry of ``metadata.yaml`` (strings only, as rosbag2)."""
        if not isinstance(key, str) or not isinstance(value, str):
            raise TypeError(f"custom_data keys and values must be str, got {key!r}: {value!r}")
        self._custom_data[key] = value
        if not self._closed:
            try:
                self._write_in_progress_file()
            except BagStorageError:
                pass  # kept in memory; metadata.yaml gets it at close

    def add_topic(
        self,
        name: str,
        type_name: str,
        qos_profiles: str | Sequence[Any] = (),
        *,
        message_definition_text: str | None = None,
        type_hash: str | None = None,
    ) -> int:
        """Register a topic; returns its MCAP channel id (in the current file).

        Args:
            name: topic name, e.g. ``/brake/pressure``.
            type_name: ``pkg/msg/Type`` (``pkg/Type`` is accepted and normalised).
            qos_profiles: the publishers' offered profiles: rclpy ``QoSProfile`` objects
                (e.g. ``[i.qos_profile for i in node.get_publishers_info_by_topic(name)]``),
                rosbag2 mappings, or rosbag2 YAML text (any metadata version).
            message_definition_text: ``ros2msg`` text to store instead of looking the type
                up (e.g. copied from another bag's schema).
            type_hash: ``type_description_hash`` to store; default: the rosidl hash when
                ``rosbags`` agrees with it (see :func:`verified_type_hash`), else ``''``.

        Raises:
            BagWriterError: the bag is closed or the topic was already added.
            LookupError: the type's ``.msg`` definition cannot be found.
            ValueError: a malformed type name or QoS profile.
        """
        self._check_open()
        if not isinstance(name, str) or not name:
            raise ValueError(f"topic name must be a non-empty string, got {name!r}")
        if name in self._topics:
            raise BagWriterError(
                f"topic {name!r} was already added to bag {str(self.path)!r} "
                f"(as {self._topics[name].type_name})"
            )
        pkg, short = normalize_type_name(type_name)
        full_type = f"{pkg}/msg/{short}"
        qos_dicts = qos_mod.parse_qos_profiles(qos_profiles)
        qos_text = qos_mod.qos_dicts_to_yaml(qos_dicts)

        same_type = next((t for t in self._topics.values() if t.type_name == full_type), None)
        if same_type is not None and message_definition_text is None:
            definition = same_type.definition
        else:
            definition = (
                message_definition_text
                if message_definition_text is not None
                else message_definition(full_type)
            )
        if type_hash is None:
            type_hash = (same_type.type_hash if same_type is not None
                         else verified_type_hash(full_type, definition))
        topic = _Topic(name, full_type, qos_dicts, qos_text, type_hash, definition)
        current = self._files[-1]
        if current.mcap is not None and current.broken is None:
            try:
                self._register(current, topic)
            except OSError as exc:
                self._break(current, exc)
        self._topics[name] = topic
        return topic.channel_id

    def _register(self, file: _File, topic: _Topic) -> None:
        schema_id = file.schemas.get(topic.type_name)
        if schema_id is None:
            schema_id = file.mcap.register_schema(
                name=topic.type_name, encoding="ros2msg", data=topic.definition.encode("utf-8")
            )
            file.schemas[topic.type_name] = schema_id
        topic.channel_id = file.mcap.register_channel(
            topic=topic.name,
            message_encoding="cdr",
            schema_id=schema_id,
            metadata={"offered_qos_profiles": topic.qos_text, "topic_type_hash": topic.type_hash},
        )

    # ------------------------------------------------------------------ writing
    def write(
        self,
        topic: str,
        cdr_bytes: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialised message.

        ``log_time_ns`` is the receive time (rosbag2's ``recv_timestamp``, the time that
        players and readers order by), ``publish_time_ns`` the send time (defaults to
        ``log_time_ns``). Messages get a per-channel sequence number 1, 2, 3, ...

        Raises:
            BagWriterError: unknown topic or closed bag.
            BagStorageError: the storage failed now or earlier (see :meth:`split`).
        """
        entry = self._topics.get(topic)
        if entry is None:
            self._check_open()
            raise BagWriterError(
                f"topic {topic!r} was not added to bag {str(self.path)!r}; call add_topic() first"
                f" (known: {sorted(self._topics)})"
            )
        if self._closed:
            self._check_open()
        current = self._files[-1]
        if current.broken is not None:
            raise self._storage_error(current, "the storage failed earlier")
        if current.count and (
            (self._max_duration_ns and log_time_ns - current.start >= self._max_duration_ns)
            or (self.max_file_size_bytes
                and current.stream.written >= self.max_file_size_bytes)
        ):
            self._split()
            current = self._files[-1]
        seq = entry.count + 1
        try:
            current.mcap.add_message(
                entry.channel_id,
                log_time_ns,
                cdr_bytes,
                log_time_ns if publish_time_ns is None else publish_time_ns,
                seq & 0xFFFFFFFF,
            )
        except OSError as exc:
            self._break(current, exc)
            raise self._storage_error(current, "cannot write a message") from None
        entry.count = seq
        self._count += 1
        current.count += 1
        if log_time_ns < current.start:
            current.start = log_time_ns
        if log_time_ns > current.end:
            current.end = log_time_ns
        if log_time_ns < self._start:
            self._start = log_time_ns
        if log_time_ns > self._end:
            self._end = log_time_ns
        if self._flush_interval_ns is not None:
            now = time.monotonic_ns()
            if now - self._chunk_opened_ns >= self._flush_interval_ns:
                self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything written so far to the kernel.

        Raises:
            BagStorageError: the storage failed (now or earlier).
        """
        self._check_open()
        current = self._files[-1]
        self._chunk_opened_ns = time.monotonic_ns()
        if current.broken is not None:
            raise self._storage_error(current, "the storage failed earlier")
        try:
            current.mcap.flush()
            if self._fsync:
                current.stream.fsync()
        except OSError as exc:
            self._break(current, exc)
            raise self._storage_error(current, "cannot write a chunk") from None

    def split(self) -> Path:
        """Finish the current file (or abandon it if its storage failed) and open the next.

        After a :class:`BagStorageError`, calling this resumes recording into a new file
        once the storage works again (freed space, fixed permissions).

        Raises:
            BagStorageError: the new file cannot be created.
        """
        self._check_open()
        self._split()
        return self.storage_path

    def _split(self) -> None:
        current = self._files[-1]
        self._finish_file(current)
        index = len(self._files)
        self._open_file(self.path / storage_file_name(self._base, index))
        self._chunk_opened_ns = time.monotonic_ns()

    # ------------------------------------------------------------------ closing
    def metadata(self) -> dict[str, Any]:
        """The ``metadata.yaml`` content (``rosbag2_bagfile_information``) as of now.

        Counts are those handed to the storage; after a storage failure :meth:`close`
        writes the counts found in the files instead.
        """
        return layout.bagfile_information(
            message_count=self._count, start_ns=self._start, end_ns=self._end,
            topics=[layout.topic_entry(t.name, t.type_name, t.qos, t.type_hash, t.count)
                    for t in self._topics.values()],
            files=[f.info() for f in self._files], custom_data=self._custom_data,
            ros_distro=self.ros_distro)

    def close(self) -> None:
        """Finish the MCAP file (last chunk, summary, indexes) and write ``metadata.yaml``.
        Idempotent.

        A file whose storage failed is rewritten from its intact records (see
        :mod:`airbrake_ros.bag.recover`) and ``metadata.yaml`` then gives what is in the
        files. Raises :class:`BagStorageError` when even that fails; the records on disk
        stay for ``airbrake bag recover``.
        """
        if self._closed:
            return
        self._closed = True
        self._finish_file(self._files[-1])
        if any(f.broken is not None for f in self._files):
            self._close_after_failure()
            return
        try:
            write_text_atomically(self.metadata_path, layout.metadata_text(self.metadata()),
                                  fsync=self._fsync)
        except OSError as exc:
            raise BagStorageError(
                f"bag {str(self.path)!r}: cannot write metadata.yaml: {exc.strerror or exc}; "
                f"the MCAP files are complete: run 'airbrake bag recover {self.path}'",
                exc, str(self.metadata_path)) from None
        self._remove_in_progress_file()

    def _close_after_failure(self) -> None:
        broken = ", ".join(f"{f.path.name} ({f.broken.strerror or f.broken})"
                           for f in self._files if f.broken is not None)
        try:
            recover_bag(self.path, keep_original=False, custom_data=self._custom_data,
                        ros_distro=self.ros_distro)
        except (RecoveryError, OSError) as exc:
            raise BagStorageError(
                f"bag {str(self.path)!r}: writing failed ({broken}) and the bag could not be "
                f"closed ({exc}); what reached the disk is kept: run "
                f"'airbrake bag recover {self.path}' once the storage works",
                exc if isinstance(exc, OSError) else None, str(self.path)) from None
        self._remove_in_progress_file()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        # Close even on an exception: what was recorded stays a complete, readable bag.
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return (
            f"BagWriter({str(self.path)!r}, {state}, topics={len(self._topics)}, "
            f"messages={self._count}, files={len(self._files)})"
        )

    # ------------------------------------------------------------------ internals
    def _check_open(self) -> None:
        if self._closed:
            raise BagWriterError(f"bag {str(self.path)!r} is closed")

    def _topic(self, topic: str) -> _Topic:
        try:
            return self._topics[topic]
        except KeyError:
            raise BagWriterError(f"topic {topic!r} is not in bag {str(self.path)!r}") from None

    def _storage_error(self, file: _File, what: str) -> BagStorageError:
        cause = file.broken
        reason = (cause.strerror or str(cause)) if cause is not None else "unknown error"
        return BagStorageError(
            f"bag {str(self.path)!r}: {what}: {reason} ({file.path.name}); everything "
            "before is on disk", cause, str(file.path))

    def _break(self, file: _File, exc: OSError) -> None:
        if file.broken is None:
            file.broken = exc
        try:
            if file.stream is not None:
                file.stream.close()
        except OSError:
            pass

    def _open_file(self, path: Path) -> None:
        file = _File(path)
        self._files.append(file)
        try:
            raw = open(path, "xb", buffering=0)  # noqa: SIM115 - closed in _finish_file
        except OSError as exc:
            # Not created: forget it (the previous file, if any, stays the current one).
            self._files.pop()
            file.broken = exc
            raise self._storage_error(file, "cannot create the MCAP file") from None
        file.stream = _UnbufferedStream(raw)
        try:
            file.mcap = Writer(
                file.stream,
                chunk_size=self.chunk_size_bytes,
                compression=self._compression,
                index_types=IndexType.ALL,
                repeat_channels=True,
                repeat_schemas=True,
                use_chunking=True,
                use_statistics=True,
                use_summary_offsets=True,
            )
            file.mcap.start(profile=layout.PROFILE, library=layout.LIBRARY)
            for topic in self._topics.values():
                self._register(file, topic)
        except OSError as exc:
            self._break(file, exc)
            raise self._storage_error(file, "cannot start the MCAP file") from None

    def _finish_file(self, file: _File) -> None:
        """Summary and indexes of ``file`` (unless broken), then close it."""
        if file.broken is None and file.mcap is not None:
            try:
                info = self.metadata()
                serialized = yaml.safe_dump(info, sort_keys=False, default_flow_style=False)
                file.mcap.add_metadata(
                    "rosbag2",
                    {"serialized_metadata": serialized, "ROS_DISTRO": self.ros_distro})
                file.mcap.finish()
                if self._fsync:
                    file.stream.fsync()
            except OSError as exc:
                file.broken = exc
        if file.stream is not None:
            try:
                file.stream.close()
            except OSError as exc:
                if file.broken is None:
                    file.broken = exc

    def _write_in_progress_file(self) -> None:
        doc = {
            "writer": layout.LIBRARY,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "started": self._started_wall,
            "ros_distro": self.ros_distro,
            "compression": self.compression,
            "chunk_size_bytes": self.chunk_size_bytes,
            "custom_data": dict(self._custom_data),
        }
        try:
            write_text_atomically(self.in_progress_path,
                                  yaml.safe_dump(doc, sort_keys=False), fsync=False)
        except OSError as exc:
            raise BagStorageError(
                f"cannot write {str(self.in_progress_path)!r}: {exc.strerror or exc}", exc,
                str(self.in_progress_path)) from None

    def _remove_in_progress_file(self) -> None:
        try:
            self.in_progress_path.unlink()
        except FileNotFoundError:
            pass
        except OSError:
            pass  # harmless: metadata.yaml exists, so the bag reads as closed
