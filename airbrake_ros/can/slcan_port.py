"""A pseudo-terminal that plays a USB-CAN adapter speaking slcan, for the loopback hub.

:class:`SlcanPort` is the hub's end of the terminal: it parses what a client (python-can's
``slcan`` interface) writes and renders the hub's frames as slcan lines; the hub
(:class:`airbrake_ros.can.socketcand_hub.SocketcandHub`) owns the I/O.
"""

from __future__ import annotations

import os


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
