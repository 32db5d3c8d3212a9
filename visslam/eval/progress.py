"""A minimal progress bar on stderr (redrawn in place on a terminal, a few lines otherwise)."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Counts finished items out of ``total`` and shows rate and elapsed time.

    On a non-terminal stream it prints at most ~10 lines so logs stay short.
    """

    def __init__(self, total: int, label: str, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.total = max(int(total), 0)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.done = 0
        self.start = time.perf_counter()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._next_line = 0

    def advance(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        if self._tty:
            self._draw("\r", "")
        elif self.done >= self._next_line or self.done == self.total:
            self._draw("", "\n")
            self._next_line = self.done + max(self.total // 10, 1)

    def _draw(self, prefix: str, suffix: str) -> None:
        elapsed = time.perf_counter() - self.start
        width = 30
        filled = int(width * self.done / self.total) if self.total else width
        bar = "#" * filled + "-" * (width - filled)
        self.stream.write(f"{prefix}{self.label} [{bar}] {self.done}/{self.total}  {elapsed:6.1f} s{suffix}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()
