"""The one progress bar of both command lines, on stderr.

On a terminal it is redrawn in place; on anything else (a log file, a pipe, a test capture) it
prints at most about ten plain lines and never a carriage return, so logs stay short and clean.
Used as a context manager it always ends its line, even when an exception leaves the block, so
an error message or the next output never continues the bar's line.
"""

from __future__ import annotations

import sys
import time
from typing import Self, TextIO


class Progress:
    """Progress of ``total`` units, drawn as ``label [#####-----] 50/100  50%  1.2 s``.

    Parameters
    ----------
    total : number of units (frames, runs; or e.g. 100 for a bar driven by fractions)
    label : text in front of the bar
    stream : where to draw (default ``sys.stderr``)
    enabled : False draws nothing
    counts : show ``done/total`` (False for a bar driven by fractions, see :meth:`__call__`)
    """

    def __init__(self, total: int, label: str, stream: TextIO | None = None, enabled: bool = True,
                 counts: bool = True) -> None:
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.counts = counts
        self.done = 0
        self.start = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._next_line = 0  # off a terminal: the count at which the next line is printed
        self._open = False  # on a terminal: a drawn line not yet ended
        self._last = ""

    def update(self, done: int) -> None:
        """Set the number of finished units and redraw if anything visible changed."""
        self.done = min(max(int(done), 0), self.total) if self.total else int(done)
        if not self.enabled:
            return
        if self._tty:
            text = self._text()
            if text != self._last:
                self.stream.write("\r" + text)
                self.stream.flush()
                self._open, self._last = True, text
        elif self.done >= self._next_line or self.done == self.total:
            self.stream.write(self._text() + "\n")
            self.stream.flush()
            self._next_line = self.done + max(self.total // 10, 1)

    def advance(self, n: int = 1) -> None:
        """``n`` more units are finished."""
        self.update(self.done + n)

    def __call__(self, fraction: float) -> None:
        """Progress callback taking the fraction done in [0, 1] (as :func:`simgen.generate.generate`)."""
        self.update(round(min(max(fraction, 0.0), 1.0) * self.total))

    def note(self, text: str) -> None:
        """Say what happens next (e.g. writing the file once the bar is full)."""
        if not self.enabled:
            return
        self.stream.write(f", {text}" if self._tty else f"{self.label}: {text}\n")
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line on a terminal (idempotent)."""
        if self.enabled and self._open:
            self.stream.write("\n")
            self.stream.flush()
            self._open = False

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _text(self) -> str:
        width = 30
        frac = self.done / self.total if self.total else 1.0
        filled = int(width * frac)
        count = f" {self.done}/{self.total}" if self.counts else ""
        elapsed = time.perf_counter() - self.start
        return f"{self.label} [{'#' * filled}{'-' * (width - filled)}]{count}  {100 * frac:3.0f}%  {elapsed:5.1f} s"
