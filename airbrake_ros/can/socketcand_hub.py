"""A loopback CAN bus for the bench's processes: the socketcand protocol on 127.0.0.1.

No SocketCAN (``vcan``) on these machines, so two processes share a CAN bus through
:class:`SocketcandHub`, a small server speaking the socketcand protocol (the one of the
``socketcand`` daemon of linux-can, in raw mode) on a loopback address: every frame a
client sends is forwarded, stamped with the hub's receive time, to every other client,
as a CAN controller would put it on the wire (no echo to the sender). python-can's
``socketcand`` interface is the client; :meth:`SocketcandHub.add_slcan_port` also puts an
slcan adapter (:class:`~airbrake_ros.can.slcan_port.SlcanPort`) on the same bus.

Run one: ``python -m airbrake_ros.cli.can_hub --port 0 --port-file FILE``.
"""

from __future__ import annotations

import ipaddress
import os
import selectors
import socket
import threading
import time
from collections import Counter

from airbrake_ros.can.slcan_port import SlcanPort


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
