"""A dependency-free progress bar on stderr: redrawn in place on a tty, one line per step
otherwise (CI logs)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Counts finished items of `total`; `advance(label)` after each one.

    Parameters
    ----------
    total : int
        Number of items.
    stream : TextIO, optional
        Defaults to ``sys.stderr``.
    enabled : bool
        ``False`` prints nothing (``--json`` keeps stdout clean either way).
    width : int
        Bar width in characters (tty mode).
    """

    def __init__(
        self,
        total: int,
        *,
        title: str = "",
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 30,
        clock: object = time.monotonic,
    ) -> None:
        if total < 0:
            raise ValueError("total must be >= 0")
        self.total = total
        self.done = 0
        self.title = title
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.width = width
        self._clock = clock
        self._start = self._now()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def _now(self) -> float:
        return float(self._clock())  # type: ignore[operator]

    def line(self, label: str = "") -> str:
        """The text of the bar for the current count (no newline)."""
        frac = 1.0 if self.total == 0 else self.done / self.total
        filled = round(frac * self.width)
        elapsed = self._now() - self._start
        remaining = 0.0 if self.done == 0 else elapsed / self.done * (self.total - self.done)
        eta = "" if self.done == 0 else f" eta {remaining:.0f}s"
        bar = "#" * filled + "." * (self.width - filled)
        head = f"{self.title} " if self.title else ""
        return f"{head}[{bar}] {self.done}/{self.total} {elapsed:.0f}s{eta} {label}".rstrip()

    def advance(self, label: str = "", n: int = 1) -> None:
        self.done = min(self.total, self.done + n)
        if not self.enabled:
            return
        if self._tty:
            end = "\n" if self.done >= self.total else ""
            self.stream.write("\r\x1b[2K" + self.line(label) + end)
        else:
            self.stream.write(self.line(label) + "\n")
        self.stream.flush()

    def message(self, text: str) -> None:
        """A log line that does not disturb the bar."""
        if not self.enabled:
            return
        prefix = "\r\x1b[2K" if self._tty else ""
        self.stream.write(prefix + text + "\n")
        self.stream.flush()
