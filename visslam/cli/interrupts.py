"""Termination signals unwind like Ctrl-C in both command lines, so ``finally`` blocks run:
temporary files are removed and no half-written output is left behind."""

from __future__ import annotations


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def unwind_on_termination() -> None:
    """Make SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread (a no-op elsewhere)."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGHUP):
        try:
            signal.signal(sig, _terminate)
        except (ValueError, OSError, AttributeError):  # not the main thread, or no such signal here
            pass
