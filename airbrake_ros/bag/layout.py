"""What a rosbag2 (Jazzy) MCAP bag directory holds, defined once for writer and recovery.

A bag is a directory ``<dir>/`` with ``<dirname>_0.mcap`` (``_1``, ``_2``, ... when split),
``metadata.yaml`` (written when the bag is closed) and, while a recording is in progress,
``recording_in_progress.yaml``. The writer (:mod:`airbrake_ros.bag.writer`) and the
recovery (:mod:`airbrake_ros.bag.recover`) both produce ``metadata.yaml``; its
``rosbag2_bagfile_information`` mapping is built here, by :func:`bagfile_information` from
:func:`topic_entry` and :func:`file_entry`, so that a closed and a recovered bag describe
their files in the same words. Imports nothing of the package.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

#: rosbag2 metadata version written (ROS 2 Jazzy writes 9; rosbags 0.11 reads up to 9).
BAG_VERSION = 9
#: Uncompressed chunk size: small so that a crash loses little (see the writer).
DEFAULT_CHUNK_SIZE = 64 * 1024
#: Written when a bag is opened, removed when it is closed: marks an unfinished recording
#: and keeps what ``metadata.yaml`` would hold that the MCAP file does not (custom data).
IN_PROGRESS_FILE = "recording_in_progress.yaml"
METADATA_FILE = "metadata.yaml"
#: rosbag2's starting_time for a bag (or file) without messages (time_point max).
EMPTY_START_NS = 2**63 - 1
#: The MCAP header's ``library`` and the in-progress file's ``writer``.
LIBRARY = "airbrake_ros.bag"
#: The MCAP profile of ROS 2 bags.
PROFILE = "ros2"

_INDEX_RE = re.compile(r"_(\d+)\.mcap$")


def storage_file_name(base: str, index: int) -> str:
    """``<base>_<index>.mcap``: rosbag2's name of file ``index`` of a bag."""
    return f"{base}_{index}.mcap"


def bag_files(directory: str | os.PathLike[str]) -> list[Path]:
    """The ``*.mcap`` files of a bag directory in split order (``x_0``, ``x_1``, ...)."""
    files = [p for p in Path(directory).iterdir() if p.is_file() and p.name.endswith(".mcap")]

    def key(p: Path):
        m = _INDEX_RE.search(p.name)
        return (p.name[: m.start()] if m else p.name[:-5], int(m.group(1)) if m else -1)
    return sorted(files, key=key)


def file_entry(name: str, message_count: int, start_ns: int, end_ns: int) -> dict[str, Any]:
    """One entry of ``files``: a storage file and the log times of its messages."""
    return {
        "path": name,
        "starting_time": {"nanoseconds_since_epoch":
                          start_ns if message_count else EMPTY_START_NS},
        "duration": {"nanoseconds": (end_ns - start_ns) if message_count else 0},
        "message_count": message_count,
    }


def topic_entry(name: str, type_name: str, offered_qos: Sequence[Mapping[str, Any]],
                type_hash: str, message_count: int,
                serialization_format: str = "cdr") -> dict[str, Any]:
    """One entry of ``topics_with_message_count`` (``offered_qos``: rosbag2 v9 mappings)."""
    return {
        "topic_metadata": {
            "name": name,
            "type": type_name,
            "serialization_format": serialization_format,
            "offered_qos_profiles": [dict(d) for d in offered_qos],
            "type_description_hash": type_hash,
        },
        "message_count": message_count,
    }


def bagfile_information(*, message_count: int, start_ns: int, end_ns: int,
                        topics: list[dict[str, Any]], files: list[dict[str, Any]],
                        custom_data: Mapping[str, str] | None,
                        ros_distro: str) -> dict[str, Any]:
    """``rosbag2_bagfile_information`` of ``metadata.yaml`` (version :data:`BAG_VERSION`)."""
    return {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": (end_ns - start_ns) if message_count else 0},
        "starting_time": {"nanoseconds_since_epoch":
                          start_ns if message_count else EMPTY_START_NS},
        "message_count": message_count,
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f["path"] for f in files],
        "files": files,
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ros_distro,
    }


def metadata_text(info: Mapping[str, Any]) -> str:
    """The text of ``metadata.yaml`` for a ``rosbag2_bagfile_information`` mapping."""
    return yaml.safe_dump({"rosbag2_bagfile_information": dict(info)}, sort_keys=False,
                          default_flow_style=False)
