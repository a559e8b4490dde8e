"""Which CAN bus, and opening it: python-can buses from :class:`CanBusSettings`.

No SocketCAN (``vcan``) on these machines: the bench's processes share a bus through the
loopback hub of :mod:`airbrake_ros.can.socketcand_hub` (python-can's ``socketcand``
interface is the client) or the slcan pseudo-terminal it serves
(:mod:`airbrake_ros.can.slcan_port`). On a real bench the same code runs over
``socketcan`` (or a USB adapter: ``slcan``, ...): only the settings change.

:func:`open_bus` opens a bus from settings; :func:`transport_alive` detects a socketcand
connection closed by the server (python-can's client then returns ``None`` from ``recv``
for ever and only ``send`` fails); :func:`describe` makes the one-line reason the bridge
and the emulator report for whatever an interface raises.
"""

from __future__ import annotations

import logging
import os
import select
import socket
from dataclasses import dataclass

from airbrake_ros.core.parameters import ParameterSet, param

SOCKETCAND_DEFAULT_PORT = 29536
#: python-can's slcan client reads its serial line byte by byte with this time-out while
#: it waits for a frame (its default, 1 ms, costs a core's fifth at idle)
SLCAN_POLL_S = 0.002


@dataclass(frozen=True)
class CanBusSettings(ParameterSet):
    """Which CAN bus to use (python-can ``interface`` and ``channel``)."""

    interface: str = param("socketcand", "python-can interface: socketcand (loopback hub "
                           "or a socketcand daemon), socketcan (a real bench), slcan, "
                           "remote (python-can-remote), virtual (one process only)")
    channel: str = param("can0", "python-can channel: socketcand/socketcan interface name, "
                         "slcan serial device, remote server URL, virtual channel name")
    host: str = param("127.0.0.1", "socketcand/remote: server address")
    port: int = param(SOCKETCAND_DEFAULT_PORT, "socketcand/remote: server TCP port",
                      low=1, high=65535)
    bitrate: int = param(250000, "bit rate for interfaces that set it (slcan, pcan, ...); "
                         "J1939: 250 kbit/s", low=10000, high=8000000)
    send_timeout_s: float = param(0.005, "longest a send may wait for room in the "
                                  "transmit buffer before it counts as failed", low=0.0,
                                  high=1.0)
    connect_timeout_s: float = param(0.2, "socketcand/remote: TCP reachability probe "
                                     "before opening the bus", low=0.01, high=10.0)
    serial_open_delay_s: float = param(0.0, "slcan: wait after opening the serial device "
                                       "(adapters that reset when opened, e.g. Arduino "
                                       "based: 2 s)", low=0.0, high=10.0)


def _probe_tcp(host: str, port: int, timeout_s: float) -> None:
    with socket.create_connection((host, port), timeout=timeout_s):
        pass


def open_bus(s: CanBusSettings):
    """A python-can bus for ``s``; raises (OSError, can.CanError, ...) when it cannot."""
    import can
    # python-can's socketcand client warns on every TCP read split across frames and logs
    # a traceback for a connection reset; the caller reports what it does about either
    logging.getLogger("can.interfaces.socketcand").setLevel(logging.CRITICAL)
    logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.CRITICAL)
    if s.interface == "socketcand":
        # python-can retries a refused connection in a busy loop for 10 s: probe first
        _probe_tcp(s.host, s.port, s.connect_timeout_s)
        bus = can.Bus(interface="socketcand", channel=s.channel, host=s.host, port=s.port,
                      tcp_tune=True)
        sock = getattr(bus, "_SocketCanDaemonBus__socket", None)
        if sock is not None:
            # python-can sends with sendall and ignores its send timeout: bound it here
            # (a server that stops reading); recv goes through select and is unaffected
            sock.settimeout(max(0.05, 10 * s.send_timeout_s))
        return bus
    if s.interface == "remote":
        url = s.channel if "://" in s.channel else f"ws://{s.host}:{s.port}/"
        _probe_tcp(s.host, s.port, s.connect_timeout_s)
        return can.Bus(interface="remote", channel=url, bitrate=s.bitrate)
    if s.interface in ("socketcan", "virtual"):
        return can.Bus(interface=s.interface, channel=s.channel)
    if s.interface == "slcan":
        device = s.channel.split("@", 1)[0]
        if not device.startswith(("socket://", "rfc2217://", "loop://")) and \
                not os.path.exists(device):
            raise FileNotFoundError(f"no serial device {device}")
        # no 2 s settling wait (python-can's default, for adapters that reset on open);
        # the serial read timeout is python-can's polling step while waiting for a frame
        return can.Bus(interface="slcan", channel=s.channel, bitrate=s.bitrate,
                       sleep_after_open=s.serial_open_delay_s, timeout=SLCAN_POLL_S)
    return can.Bus(interface=s.interface, channel=s.channel, bitrate=s.bitrate)


def transport_alive(bus) -> bool:
    """False when a socketcand server closed the connection (other buses: True)."""
    sock = getattr(bus, "_SocketCanDaemonBus__socket", None)
    if sock is None:
        return True
    try:
        readable, _, _ = select.select([sock], [], [], 0)
        if not readable:
            return True
        data = sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
    except (BlockingIOError, InterruptedError, TimeoutError):
        return True
    except (OSError, ValueError):
        return False
    return len(data) > 0


def describe(exc: BaseException) -> str:
    """One short line: the exception's type and the first line of its message."""
    text = str(exc).split("Traceback", 1)[0].strip()
    text = text.splitlines()[0].strip() if text else ""
    return f"{type(exc).__name__}: {text}"[:160] if text else type(exc).__name__


def make_message(can_id: int, data: bytes, extended: bool = True):
    """A python-can data frame (29-bit identifier unless ``extended`` is False)."""
    import can
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=extended)
