"""CAN transport for the bench: python-can buses, a loopback socketcand hub, the bridge's I/O.

No SocketCAN (``vcan``) on these machines, so two processes share a CAN bus through
:class:`SocketcandHub`, a small server speaking the socketcand protocol (the one of the
``socketcand`` daemon of linux-can, in raw mode) on 127.0.0.1: every frame a client sends
is forwarded, stamped with the hub's receive time, to every other client, as a CAN
controller would put it on the wire (no echo to the sender). python-can's ``socketcand``
interface is the client. On a real bench the same code runs over ``socketcan`` (or a USB
adapter: ``slcan``, ...): only :class:`CanBusSettings` change.

:func:`open_bus` opens a python-can bus from settings; :func:`transport_alive` detects a
socketcand connection closed by the server (python-can's client then returns ``None``
from ``recv`` for ever and only ``send`` fails). :class:`CanBridgeEngine` is the
ROS-free part of the ``can_bridge`` node: a receive thread (decoding, supervision,
reconnection, the safe-state frames) and sends bounded by a time-out, so that a blocked or
failing bus never blocks the ROS executor for long and never raises into it.

Run a hub: ``python -m airbrake_ros.can.transport hub --port 0 --port-file FILE``.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import select
import selectors
import signal
import socket
import statistics
import sys
import threading
import time
from collections import Counter, deque
from dataclasses import dataclass
from typing import Callable

from airbrake_ros.core.can import codec as cc
from airbrake_ros.core.can.link import LinkParameters, LinkSupervisor, Transition
from airbrake_ros.core.parameters import param
from airbrake_ros.core.valve_driver import (MODE_HOLD, MODE_VENT, ValveCommand,
                                            command_rejection_reason)

log = logging.getLogger("airbrake_ros.can.transport")

SOCKETCAND_DEFAULT_PORT = 29536
#: python-can's slcan client reads its serial line byte by byte with this time-out while
#: it waits for a frame (its default, 1 ms, costs a core's fifth at idle)
SLCAN_POLL_S = 0.002


# ------------------------------------------------------------------------ bus settings

@dataclass(frozen=True)
class CanBusSettings:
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
    import can
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=extended)


def set_timer_slack_ns(ns: int = 1) -> bool:
    """Lower this thread's timer slack (prctl PR_SET_TIMERSLACK): tighter wake-ups."""
    try:
        import ctypes
        return ctypes.CDLL("libc.so.6", use_errno=True).prctl(29, int(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


# ------------------------------------------------------------------- the socketcand hub

def check_loopback(host: str) -> str:
    """``host`` if it resolves to a loopback address; servers here never bind elsewhere."""
    addr = socket.gethostbyname(host)
    if not ipaddress.ip_address(addr).is_loopback:
        raise ValueError(f"{host} ({addr}) is not a loopback address: the hub binds to "
                         "loopback only")
    return addr


class _Client:
    __slots__ = ("sock", "inbuf", "outbuf", "state", "channel", "live_from", "peer")

    def __init__(self, sock, peer):
        self.sock = sock
        self.peer = peer
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        self.state = "hello"       # -> open -> raw
        self.channel = ""
        self.live_from = float("inf")


class SlcanPort:
    """The hub's end of a pseudo-terminal that plays a USB-CAN adapter speaking slcan.

    slcan (the Lawicel ASCII protocol of cheap USB-CAN adapters, python-can's ``slcan``
    interface) runs over a serial line; here the line is a pseudo-terminal whose other end
    (``path``, and the symbolic link ``link`` to it) a client opens as its serial device.
    The adapter answers the set-up commands (``C`` close, ``S0``-``S8``/``s`` bit rate,
    ``O``/``L`` open, ``V``/``N``/``F`` queries: ``\r`` or, unknown, ``\a``), and while
    open puts the client's ``t``/``T`` frames on the hub's bus (answered ``z``/``Z``) and
    writes the bus's frames as ``t``/``T`` lines. It keeps the terminal's other end open
    itself, so that a client that closes and reopens finds the same device; a reopened
    client does not get the frames that waited while it was away (flushed on ``O``).
    Writes never block: what the client does not read is dropped beyond ``max_buffer``.
    """

    def __init__(self, link: str = "", max_buffer: int = 1 << 16):
        import termios
        import tty
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave, termios.TCSANOW)   # no echo, no line editing
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.link = link
        self.max_buffer = max_buffer
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        self.is_open = False
        self.channel = ""           # the hub channel it is on (set by the hub)
        if link:
            tmp = f"{link}.{os.getpid()}.tmp"
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.path, tmp)
            os.replace(tmp, link)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass
        if self.link:
            try:
                if os.readlink(self.link) == self.path:
                    os.unlink(self.link)
            except OSError:
                pass

    def fileno(self) -> int:
        return self.master

    def frame_line(self, can_id: str, hexdata: str) -> bytes | None:
        """An slcan line for a frame of the hub (id: 3 or 8 hex digits); None for CAN FD."""
        dlc = len(hexdata) // 2
        if dlc > 8:
            return None
        kind = "T" if len(can_id) == 8 else "t"
        return f"{kind}{can_id}{dlc}{hexdata}\r".encode("ascii")

    def commands(self, data: bytes):
        """Parse what the client wrote: yields (reply bytes, frame (id, hex) or None)."""
        self.inbuf += data
        while True:
            end = -1
            for i, b in enumerate(self.inbuf):
                if b in (0x0D, 0x07):
                    end = i
                    break
            if end < 0:
                if len(self.inbuf) > 256:       # garbage without a terminator
                    self.inbuf.clear()
                return
            line = bytes(self.inbuf[:end]).decode("ascii", "replace").strip()
            del self.inbuf[:end + 1]
            yield self._command(line)

    def _command(self, line: str):
        if not line:
            return b"\r", None
        c = line[0]
        if c in "tTrR":
            frame = self._parse_frame(line)
            if frame is None or not self.is_open:
                return b"\a", None
            return (b"Z\r" if c in "TR" else b"z\r"), frame
        if c == "C":
            self.is_open = False
            return b"\r", None
        if c in "OL":
            self.is_open = True
            self.outbuf.clear()
            try:
                import termios
                termios.tcflush(self.slave, termios.TCIFLUSH)  # what waited meanwhile
            except OSError:
                pass
            return b"\r", None
        if (c == "S" and line[1:] in tuple("012345678")) or c in "sZXWMm":
            return b"\r", None
        if c == "V":
            return b"V0101\r", None
        if c == "v":
            return b"v0101\r", None
        if c == "N":
            return b"NAB01\r", None
        if c == "F":
            return b"F00\r", None
        return b"\a", None

    @staticmethod
    def _parse_frame(line: str) -> tuple[str, str] | None:
        try:
            ext = line[0] in "TR"
            n = 8 if ext else 3
            can_id = line[1:1 + n].upper()
            value = int(can_id, 16)
            dlc = int(line[1 + n])
            if len(can_id) != n or value > (0x1FFFFFFF if ext else 0x7FF) or dlc > 8:
                return None
            if line[0] in "rR":
                return None          # remote frames: not on this bus
            hexdata = line[2 + n:2 + n + 2 * dlc].upper()
            if len(hexdata) != 2 * dlc or len(line) != 2 + n + 2 * dlc:
                return None
            bytes.fromhex(hexdata)
        except (ValueError, IndexError):
            return None
        return can_id, hexdata


class SocketcandHub:
    """A loopback CAN bus: socketcand protocol (raw mode) over TCP, one thread.

    A client is sent ``< hi >``, opens a channel (``< open can0 >``), switches to raw mode
    and then sends ``< send ID DLC B0 .. >`` and receives ``< frame ID SEC.USEC HEX >``.
    Frames go to every other raw-mode client on the same channel. A client gets frames
    from ``join_delay_s`` after its ``< rawmode >`` on (python-can's client reads the
    handshake answer with one ``recv`` and must not find a frame glued to it); a client
    that does not read is skipped once ``max_buffer`` bytes wait for it (counted as
    dropped): the hub never blocks.
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, *, join_delay_s: float = 0.05,
                 max_buffer: int = 1 << 20):
        self.host = check_loopback(host)
        self.join_delay_s = join_delay_s
        self.max_buffer = max_buffer
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((self.host, port))
        self._listener.listen(16)
        self._listener.setblocking(False)
        self.port = self._listener.getsockname()[1]
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._listener, selectors.EVENT_READ, None)
        self._clients: dict[int, _Client] = {}
        self._stop = threading.Event()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self.stats = Counter()
        self._thread: threading.Thread | None = None
        self._slcan: list[SlcanPort] = []

    def add_slcan_port(self, link: str = "", channel: str = "can0") -> SlcanPort:
        """Serve an slcan adapter on a new pseudo-terminal (linked at ``link``), on
        ``channel`` of this bus; before :meth:`start`/:meth:`serve_forever`."""
        port = SlcanPort(link)
        port.channel = channel
        self._slcan.append(port)
        self._sel.register(port.master, selectors.EVENT_READ, port)
        return port

    # --- life cycle
    def start(self) -> "SocketcandHub":
        self._thread = threading.Thread(target=self.serve_forever, name="can-hub",
                                        daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        for c in list(self._clients.values()):
            self._drop(c)
        for port in self._slcan:
            port.close()
        for s in (self._listener, self._wake_r, self._wake_w):
            try:
                s.close()
            except OSError:
                pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.close()

    @property
    def clients(self) -> int:
        return sum(1 for c in self._clients.values() if c.state == "raw")

    # --- loop
    def serve_forever(self) -> None:
        while not self._stop.is_set():
            for key, events in self._sel.select(timeout=0.5):
                if key.data == "wake":
                    try:
                        self._wake_r.recv(64)
                    except OSError:
                        pass
                    continue
                if key.data is None:
                    self._accept()
                    continue
                client = key.data
                if isinstance(client, SlcanPort):
                    if events & selectors.EVENT_READ:
                        self._read_slcan(client)
                    if events & selectors.EVENT_WRITE:
                        self._flush_slcan(client)
                    continue
                if events & selectors.EVENT_READ:
                    self._read(client)
                if events & selectors.EVENT_WRITE and client.sock.fileno() >= 0:
                    self._flush(client)

    def _accept(self) -> None:
        try:
            sock, peer = self._listener.accept()
        except OSError:
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(sock, peer)
        self._clients[id(client)] = client
        self._sel.register(sock, selectors.EVENT_READ, client)
        self.stats["connections"] += 1
        self._queue(client, b"< hi >")

    def _drop(self, client: _Client) -> None:
        try:
            self._sel.unregister(client.sock)
        except (KeyError, ValueError, OSError):
            pass
        self._clients.pop(id(client), None)
        try:
            client.sock.close()
        except OSError:
            pass

    def _read(self, client: _Client) -> None:
        try:
            data = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            self._drop(client)
            return
        client.inbuf += data
        buf = client.inbuf
        while True:
            start = buf.find(b"<")
            if start < 0:
                buf.clear()
                break
            end = buf.find(b">", start)
            if end < 0:
                if len(buf) - start > 4096:
                    buf.clear()
                else:
                    del buf[:start]
                break
            token = bytes(buf[start + 1:end]).decode("ascii", "replace").split()
            del buf[:end + 1]
            self._command(client, token)

    def _command(self, client: _Client, token: list[str]) -> None:
        if not token:
            return
        if client.state == "hello":
            if token[0] == "open" and len(token) == 2:
                client.channel = token[1]
                client.state = "open"
                self._queue(client, b"< ok >")
            else:
                self._queue(client, b"< error unexpected command >")
            return
        if client.state == "open":
            if token[0] == "rawmode":
                client.state = "raw"
                client.live_from = time.monotonic() + self.join_delay_s
                self._queue(client, b"< ok >")
            else:
                self._queue(client, b"< error unexpected command >")
            return
        if token[0] != "send":
            return  # echo, filters, ...: not needed by python-can
        frame = self._parse_send(token)
        if frame is None:
            self.stats["malformed"] += 1
            return
        self._forward(client, client.channel, *frame)

    def _forward(self, sender, channel: str, can_id: str, hexdata: str) -> None:
        """A frame from ``sender`` (a TCP client or an slcan port) to everyone else."""
        self.stats["frames_in"] += 1
        line = f"< frame {can_id} {time.time():.6f} {hexdata} >".encode("ascii")
        now = time.monotonic()
        for other in list(self._clients.values()):
            if other is sender or other.state != "raw" or other.channel != channel:
                continue
            if now < other.live_from:
                continue
            if len(other.outbuf) > self.max_buffer:
                self.stats["dropped"] += 1
                continue
            self._queue(other, line)
            self.stats["frames_out"] += 1
        for port in self._slcan:
            if port is sender or not port.is_open or port.channel != channel:
                continue
            text = port.frame_line(can_id, hexdata)
            if text is None:
                continue
            if len(port.outbuf) > port.max_buffer:
                self.stats["dropped"] += 1
                continue
            self._queue_slcan(port, text)
            self.stats["frames_out"] += 1

    # --- slcan ports
    def _read_slcan(self, port: SlcanPort) -> None:
        try:
            data = os.read(port.master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:   # EIO: nobody has the other end open (we keep it: not here)
            return
        for reply, frame in port.commands(data):
            self._queue_slcan(port, reply)
            if frame is not None:
                self._forward(port, port.channel, *frame)

    def _queue_slcan(self, port: SlcanPort, data: bytes) -> None:
        was_empty = not port.outbuf
        port.outbuf += data
        if was_empty:
            self._flush_slcan(port)

    def _flush_slcan(self, port: SlcanPort) -> None:
        try:
            sent = os.write(port.master, port.outbuf)
            del port.outbuf[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            port.outbuf.clear()
        try:
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if port.outbuf else 0)
            self._sel.modify(port.master, events, port)
        except (KeyError, ValueError, OSError):
            pass

    @staticmethod
    def _parse_send(token: list[str]) -> tuple[str, str] | None:
        # < send ID DLC B0 B1 ... >  (ID: 3 hex digits standard, 8 extended)
        if len(token) < 3:
            return None
        can_id = token[1].upper()
        try:
            value = int(can_id, 16)
            dlc = int(token[2], 16)
            data = bytes(int(b, 16) for b in token[3:3 + dlc])
        except ValueError:
            return None
        if len(can_id) == 3:
            if value > 0x7FF:
                return None
        elif len(can_id) == 8:
            if value > 0x1FFFFFFF:
                return None
        else:
            return None
        if not 0 <= dlc <= 64 or len(data) != dlc or len(token) != 3 + dlc:
            return None
        return can_id, data.hex().upper()

    def _queue(self, client: _Client, data: bytes) -> None:
        was_empty = not client.outbuf
        client.outbuf += data
        if was_empty:
            self._flush(client)

    def _flush(self, client: _Client) -> None:
        try:
            sent = client.sock.send(client.outbuf)
            del client.outbuf[:sent]
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop(client)
            return
        try:
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.outbuf else 0)
            self._sel.modify(client.sock, events, client)
        except (KeyError, ValueError, OSError):
            pass


# ------------------------------------------------------------------ the bridge's I/O

@dataclass
class EngineCallbacks:
    """Called from the receive thread with the decoded value, the engine's (monotonic)
    time of reception and the frame's own time stamp (python-can's ``timestamp``: the
    kernel's receive time on socketcan, the hub's on socketcand; wall-clock seconds)."""

    on_pressures: Callable[[cc.PressureStatus, float, float], None] = lambda v, t, f: None
    on_state: Callable[[cc.ValveStatus, float, float], None] = lambda v, t, f: None
    on_brakes: Callable[[cc.VehicleBrakes, float, float], None] = lambda v, t, f: None
    on_transition: Callable[[Transition], None] = lambda tr: None


class CanBridgeEngine:
    """Valve commands to the bus, status frames from it; supervision; no ROS.

    :meth:`submit_command` (any thread, e.g. the ROS executor) sends a controller command
    at once while the link is ``ok``; otherwise, and while the controller is silent, the
    receive thread sends the safe state (``safe_state``: hold or vent) every
    ``safe_command_period_s``. Sends are serialised (the alive counter leaves in order)
    and bounded by ``send_timeout_s``; a failed send is counted, never raised, and
    ``tx_failure_limit`` failures in a row (or a broken connection) reopen the bus.
    Callbacks run in the receive thread.
    """

    def __init__(self, bus_settings: CanBusSettings, link: LinkParameters,
                 protocol: cc.ValveProtocol, *, safe_state: str = "hold",
                 command_timeout_s: float = 0.1, max_counter_delta: int = 3,
                 callbacks: EngineCallbacks | None = None,
                 bus_factory: Callable = open_bus, clock: Callable[[], float] = time.monotonic):
        self.bus_settings = bus_settings
        self.protocol = protocol
        self.safe_mode = MODE_VENT if safe_state == "vent" else MODE_HOLD
        self.callbacks = callbacks or EngineCallbacks()
        self._factory = bus_factory
        self._clock = clock
        self.clock = clock
        self.decoder = cc.FrameDecoder(protocol, cc.BRIDGE_RX,
                                       max_counter_delta=max_counter_delta)
        self.link = LinkSupervisor(link, cc.BRIDGE_RX, command_timeout_s=command_timeout_s,
                                   now_s=clock())
        self._lock = threading.RLock()       # supervisor, decoder, statistics
        self._bus = None
        self._bus_lock = threading.Lock()    # the bus object's life cycle and every send
        self._drop_request: str | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._counter = cc.AliveCounter()    # only under _bus_lock
        self._last_sequence = 0
        self._sent_at: dict[int, float] = {}  # sequence byte -> send time (echo latency)
        self._echo_ms: deque = deque(maxlen=500)
        self._full_sequence: dict[int, int] = {}
        self.last_echo_sequence = 0
        self.tx_stats = Counter()
        self.command_rejected = Counter()
        self.module_rejected_total = 0
        self._module_rejected_raw: int | None = None
        self.last_brakes: cc.VehicleBrakes | None = None
        self.last_state: cc.ValveStatus | None = None
        # the receive loop comes round at least every 50 ms (its longest wait): a longer
        # gap is this process standing still (CPU, the GIL held by a blocked call)
        self.rx_gap_max_s = 0.0
        self.rx_stalls = 0           # gaps over RX_STALL_S
        self.rx_last_stall: tuple[float, float] | None = None   # (gap s, wall time)

    # --- life cycle --------------------------------------------------------------
    def start(self) -> "CanBridgeEngine":
        self._threads = [threading.Thread(target=self._rx_loop, name="can-rx", daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        with self._bus_lock:
            self._close_bus_locked()

    # --- commands ----------------------------------------------------------------
    def submit_command(self, cmd: ValveCommand, sample_counter: int | None = None
                       ) -> str | None:
        """Send a controller command; returns why it was not sent, or None.

        ``sample_counter``: the alive counter of the VALVE_PRESSURES frame whose sample the
        command answers (the module measures the loop latency with it), if known.
        """
        now = self._clock()
        reason = command_rejection_reason(cmd)
        with self._lock:
            if reason is not None:
                self.command_rejected[reason] += 1
                return f"rejected: {reason}"
            self.link.on_controller_command(now)
            if not self.link.forward_commands(now):
                self.tx_stats["commands_held"] += 1
                return f"held: link {self.link.state}"
            self._last_sequence = int(cmd.sequence)
            self._full_sequence[int(cmd.sequence) & 0xFF] = int(cmd.sequence)
        return self._transmit(cmd.supply_duty, cmd.exhaust_duty, cmd.mode, cmd.sequence,
                              "command", sample_counter)

    def _send_safe_if_due(self, now: float) -> None:
        with self._lock:
            if not self.link.safe_command_due(now):
                return
            self.link.on_safe_sent(now)
            sequence = self._last_sequence
        s, e = (0.0, 1.0) if self.safe_mode == MODE_VENT else (0.0, 0.0)
        self._transmit(s, e, self.safe_mode, sequence, "safe")

    def _transmit(self, supply: float, exhaust: float, mode: int, sequence: int,
                  kind: str, sample_counter: int | None = None) -> str | None:
        with self._bus_lock:
            bus = self._bus
            if bus is None:
                self.tx_stats["no_bus"] += 1
                return "no bus"
            can_id, data = self.protocol.encode_command(supply, exhaust, mode, sequence,
                                                        self._counter.next(), sample_counter)
            try:
                bus.send(make_message(can_id, data), timeout=self.bus_settings.send_timeout_s)
            except Exception as exc:  # noqa: BLE001 - CanError, OSError, timeout, ...
                text = describe(exc)
                with self._lock:
                    self.tx_stats["send_failed"] += 1
                    self.tx_stats[f"send_failed:{type(exc).__name__}"] += 1
                    drop = self.link.on_send_failed(self._clock(), text)
                if (drop or isinstance(exc, (ConnectionError, socket.timeout))) \
                        and self._drop_request is None:
                    self._drop_request = f"send failed: {text}"
                return f"send failed: {text}"
            sent = self._clock()
        with self._lock:
            self.link.on_send_ok()
            self.tx_stats[f"sent_{kind}"] += 1
            if kind == "command":
                self._sent_at[int(sequence) & 0xFF] = sent
        return None

    # --- threads -----------------------------------------------------------------
    RX_STALL_S = 0.1

    def _rx_loop(self) -> None:
        set_timer_slack_ns(1)
        last: float | None = None    # start of the previous pass with a bus
        while not self._stop.is_set():
            now = self._clock()
            bus = self._bus
            if bus is not None and last is not None:
                gap = now - last
                if gap > self.rx_gap_max_s:
                    self.rx_gap_max_s = gap
                if gap > self.RX_STALL_S:
                    self.rx_stalls += 1
                    self.rx_last_stall = (gap, time.time())
            last = now if bus is not None else None
            if bus is None:
                self._maybe_connect(now)
                self._emit()
                if self._bus is None:
                    with self._lock:
                        wait = self.link.next_connect_s - self._clock()
                    self._stop.wait(min(max(wait, 0.001), 0.1))
                continue
            if self._drop_request is not None:
                self._drop(self._drop_request)
                continue
            with self._lock:
                deadline = self.link.next_deadline(now)
            timeout = min(max(deadline - now, 0.0), 0.05)
            try:
                msg = bus.recv(timeout)
            except Exception as exc:  # noqa: BLE001 - the bus went away
                self._drop(f"receive failed: {describe(exc)}")
                continue
            now = self._clock()
            if msg is None:
                if not transport_alive(bus):
                    self._drop("connection closed by the server")
                    continue
            else:
                # take every frame already waiting before judging time-outs: after a
                # scheduling delay the pressures and the state frame of one period wait
                # together, and polling between them would find the second one late
                drained = 0
                while msg is not None:
                    self._handle(msg, now)
                    drained += 1
                    if drained >= 256:
                        break
                    try:
                        msg = bus.recv(0.0)
                    except Exception as exc:  # noqa: BLE001
                        self._drop(f"receive failed: {describe(exc)}")
                        break
                    now = self._clock()
                if self._bus is None:
                    continue
            with self._lock:
                self.link.poll(now)
            self._send_safe_if_due(now)
            self._emit()

    def _maybe_connect(self, now: float) -> None:
        with self._lock:
            if not self.link.connect_due(now):
                return
        try:
            bus = self._factory(self.bus_settings)
        except Exception as exc:  # noqa: BLE001 - anything the interface raises
            with self._lock:
                self.link.on_connect_failed(self._clock(), describe(exc))
            return
        with self._bus_lock:
            self._bus = bus
            self._drop_request = None
        with self._lock:
            self.decoder.reset_counters()
            self.link.on_connected(self._clock())

    def _close_bus_locked(self) -> None:
        bus, self._bus = self._bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001
                pass

    def _drop(self, reason: str) -> None:
        with self._bus_lock:
            self._close_bus_locked()
            self._drop_request = None
        with self._lock:
            self.decoder.reset_counters()
            self.link.on_disconnected(self._clock(), reason)

    def _handle(self, msg, now: float) -> None:
        try:
            data = bytes(msg.data[:msg.dlc]) if msg.data is not None else b""
            can_id = int(msg.arbitration_id)
            ext, err, rtr = bool(msg.is_extended_id), bool(msg.is_error_frame), \
                bool(msg.is_remote_frame)
            stamp = float(msg.timestamp)
        except Exception:  # noqa: BLE001 - a strange object from a strange interface
            data, can_id, ext, err, rtr, stamp = b"", -1, True, False, False, 0.0
        with self._lock:
            result = self.decoder.decode(can_id, data, is_extended=ext, is_error_frame=err,
                                         is_remote=rtr)
            if result.rejected:
                self.link.on_rejected(result.reason, now)
                return
            if not result.accepted:
                return
            if result.name == "BRAKES":
                self.last_brakes = result.value
            elif result.name == "VALVE_STATE":
                st: cc.ValveStatus = result.value
                self.last_state = st
                if self._module_rejected_raw is not None:
                    self.module_rejected_total += (st.rejected_commands
                                                   - self._module_rejected_raw) % 256
                self._module_rejected_raw = st.rejected_commands
                fault = None
                if st.sensor_fault:
                    fault = ", ".join(f for f in st.faults if f.endswith("sensor")) + " fault"
                self.link.on_status("VALVE_STATE", now, fault)
            else:
                ps: cc.PressureStatus = result.value
                sent = self._sent_at.pop(ps.command_sequence, None)
                if sent is not None:
                    self._echo_ms.append((now - sent) * 1e3)
                self.last_echo_sequence = self._full_sequence.get(ps.command_sequence,
                                                                  ps.command_sequence)
                self.link.on_status("VALVE_PRESSURES", now)
        try:
            if result.name == "VALVE_PRESSURES":
                self.callbacks.on_pressures(result.value, now, stamp)
            elif result.name == "VALVE_STATE":
                self.callbacks.on_state(result.value, now, stamp)
            elif result.name == "BRAKES":
                self.callbacks.on_brakes(result.value, now, stamp)
        except Exception:  # noqa: BLE001 - a callback error must not stop the bus
            log.exception("bridge callback failed")

    def _emit(self) -> None:
        with self._lock:
            transitions = self.link.pop_transitions()
        for tr in transitions:
            try:
                self.callbacks.on_transition(tr)
            except Exception:  # noqa: BLE001
                log.exception("transition callback failed")

    # --- reporting ----------------------------------------------------------------
    def snapshot(self) -> dict:
        with self._lock:
            out = dict(self.link.summary())
            st = self.decoder.stats
            out.update({f"frames_accepted_{k.lower()}": v for k, v in st.accepted.items()})
            out["frames_rejected"] = st.rejected_count
            out.update({f"rejected_{k}": v for k, v in sorted(st.rejected.items())})
            out["last_reject_reason"] = st.last_reject_reason or ""
            out["frames_ignored_foreign"] = st.ignored.get("foreign", 0)
            out.update({f"tx_{k}": v for k, v in sorted(self.tx_stats.items())})
            out.update({f"command_rejected_{k}": v
                        for k, v in sorted(self.command_rejected.items())})
            out["module_rejected_commands"] = self.module_rejected_total
            out["rx_loop_gap_max_ms"] = round(self.rx_gap_max_s * 1e3, 1)
            out["rx_loop_stalls_over_100ms"] = self.rx_stalls
            if self._echo_ms:
                out["command_echo_ms_median"] = round(statistics.median(self._echo_ms), 3)
            if self.last_state is not None:
                out["module_mode"] = self.last_state.mode
                out["module_command_timeout"] = self.last_state.command_timeout
                out["module_faults"] = ",".join(self.last_state.faults)
            if self.last_brakes is not None:
                b = self.last_brakes
                out["vehicle_brake_application_kpa"] = (
                    "n/a" if b.application_pressure_pa is None
                    else b.application_pressure_pa / 1e3)
            return out


# ------------------------------------------------------------------------- command line

def set_realtime_priority(priority: int) -> str | None:
    """SCHED_FIFO at ``priority`` for this process (0: leave it); None or why it failed."""
    set_timer_slack_ns(1)
    if priority <= 0:
        return None
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"SCHED_FIFO {priority} not available ({exc}); normal scheduling"
    return None


def _hub_main(args) -> int:
    hub = SocketcandHub(args.host, args.port)
    for link in args.slcan_link:
        port = hub.add_slcan_port(link)
        print(f"can hub: slcan adapter on {port.path} (link {link})", flush=True)
    why = set_realtime_priority(args.rt_priority)
    if why:
        print(f"can hub: {why}", flush=True)
    if args.port_file:
        tmp = f"{args.port_file}.tmp"
        with open(tmp, "w", encoding="ascii") as f:
            f.write(f"{hub.port}\n")
        os.replace(tmp, args.port_file)
    print(f"can hub: socketcand protocol on {hub.host}:{hub.port}", flush=True)

    def stop(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, stop)
    try:
        hub.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        print(f"can hub: stopped; {dict(hub.stats)}", flush=True)
        hub.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m airbrake_ros.can.transport",
                                     description="CAN transport tools of the bench")
    sub = parser.add_subparsers(dest="command", required=True)
    hub = sub.add_parser("hub", help="a loopback CAN bus (socketcand protocol)")
    hub.add_argument("--host", default="127.0.0.1", help="loopback address to bind")
    hub.add_argument("--port", type=int, default=SOCKETCAND_DEFAULT_PORT,
                     help="TCP port (0: any free port, see --port-file)")
    hub.add_argument("--port-file", default="", help="write the bound port to this file")
    hub.add_argument("--slcan-link", action="append", default=[], metavar="PATH",
                     help="also serve an slcan (Lawicel) USB-CAN adapter on a new "
                          "pseudo-terminal, symbolically linked at PATH (a client opens "
                          "PATH as its serial device: python-can interface slcan)")
    hub.add_argument("--rt-priority", type=int, default=0,
                     help="SCHED_FIFO priority (needs root; 0: normal scheduling): the "
                          "bus's timing should not depend on the bench computer's load")
    args = parser.parse_args(argv)
    try:
        if args.command == "hub":
            return _hub_main(args)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
