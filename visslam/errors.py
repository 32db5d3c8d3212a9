"""One exception tree for the whole toolkit; the CLI turns any of these into one line."""

from __future__ import annotations


class VisslamError(Exception):
    """Root of every error this toolkit raises on purpose (bad input, bad config)."""


class DatasetError(VisslamError, ValueError):
    """A dataset file is unreadable or violates the course format (names file and key)."""

    def __init__(self, path: object, key: str | None, message: str) -> None:
        self.path = str(path)
        self.key = key
        where = f"{self.path}: key '{key}'" if key else self.path
        super().__init__(f"{where}: {message}")


class ConfigError(VisslamError, ValueError):
    """A configuration (CLI option, TOML file) is invalid (names file and field)."""


class SolverError(VisslamError, RuntimeError):
    """A numerical solver gave up (e.g. GTSAM's optimizer on an indeterminate system)."""


class FilterError(VisslamError, RuntimeError):
    """A filter run produced a non-finite estimate (inputs or options out of any sane range)."""


def describe_os_error(exc: OSError) -> str:
    """``exc`` as "path: reason" (or "path -> other: reason"), without Python's ``[Errno N]``."""
    reason = exc.strerror or str(exc)
    if exc.filename is not None and exc.filename2 is not None:
        return f"{exc.filename} -> {exc.filename2}: {reason}"
    if exc.filename is not None:
        return f"{exc.filename}: {reason}"
    return reason


class ImageError(VisslamError, ValueError):
    """An image folder or image file is missing, unreadable or inconsistent (names the file)."""


def one_line(text: object) -> str:
    """``text`` with control characters (newlines, record separators, ...) escaped, so an error
    that quotes a user's value stays on one line."""
    s = str(text)
    return s if s.isprintable() else "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)
