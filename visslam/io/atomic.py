"""Atomic file output: write to a temporary file in the target folder, then rename.

A crash or an exception mid-write never leaves a half-written file and never clobbers the
previous one; the rename is atomic on POSIX within one file system.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> Path:
    """Call ``write(fh)`` on a temporary binary file next to ``path`` and rename it into place.

    The file gets the permissions of a normally created file (``0o666 & ~umask``), not the
    ``0o600`` of :func:`tempfile.mkstemp`. Returns ``path`` as a :class:`Path`.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(p)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p


STALE_AFTER_S = 3600.0  # a temporary older than this was left by a killed process


def remove_stale_temporaries(path: Path, older_than_s: float = STALE_AFTER_S) -> int:
    """Delete temporaries of :func:`atomic_write` for ``path`` that a killed process left behind
    (``.NAME.*.tmp`` older than ``older_than_s``); returns how many were removed."""
    removed = 0
    now = time.time()
    for t in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            if now - t.stat().st_mtime > older_than_s:
                t.unlink()
                removed += 1
        except OSError:  # raced with another writer, or not ours to remove: leave it
            pass
    return removed
