"""Progress of the long commands: a bar redrawn in place on a terminal, a plain line now
and then otherwise (a log file, CI), on stderr so that the results on stdout stay clean."""

from __future__ import annotations

import sys
import time

WIDTH = 30
#: Not a terminal: a line at most this often (and the last one).
LINE_PERIOD_S = 5.0


class Progress:
    """``progress(done, total, what)``; :meth:`close` ends the bar's line."""

    def __init__(self, label: str, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self._last_line = -float("inf")
        self._drawn = False

    def __call__(self, done: int, total: int, what: str = "") -> None:
        fraction = done / total if total else 1.0
        text = f"{self.label}: {done}/{total} {what}"
        if self.tty:
            filled = round(WIDTH * fraction)
            bar = "#" * filled + "-" * (WIDTH - filled)
            self.stream.write(f"\r\x1b[K{self.label} [{bar}] {100 * fraction:3.0f} % "
                              f"{done}/{total} {what}")
            self._drawn = True
        else:
            now = time.monotonic()
            if done >= total or now - self._last_line >= LINE_PERIOD_S:
                self._last_line = now
                self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False
