"""The valve's protocol as the bench's processes load it: the DBC of the ``dbc_file``
parameter, or the one shipped in ``config/`` when it is empty."""

from __future__ import annotations

from pathlib import Path

from airbrake_ros.core.can.codec import ValveProtocol
from airbrake_ros.system.config import config_dir

DEFAULT_DBC = "airbrake_valve.dbc"


def default_dbc_path() -> Path:
    """``config/airbrake_valve.dbc`` (source tree or installed share directory)."""
    return config_dir() / DEFAULT_DBC


def valve_protocol(dbc_file: str | Path = "") -> ValveProtocol:
    """The protocol of ``dbc_file``; empty: of :func:`default_dbc_path`."""
    return ValveProtocol(dbc_file or default_dbc_path())
