"""Atomic file output: write to a temporary file in the target folder, then rename.

A crash or an exception mid-write never leaves a half-written file and never clobbers the
previous one; the rename is atomic on POSIX within one file system.
"""

from __future__ import annotations

import os
import re
import socket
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
    fd, tmp = tempfile.mkstemp(prefix=temporary_prefix(p.name), suffix=".tmp", dir=p.parent)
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


STALE_AFTER_S = 3600.0  # a temporary older than this was left by a killed process, whoever made it

# The host in a temporary's name: a pid means nothing on another machine sharing the folder.
_HOST = re.sub(r"[^A-Za-z0-9_]", "_", socket.gethostname()) or "host"
_OWNER = re.compile(r"(?P<host>[A-Za-z0-9_]+)-(?P<pid>[0-9]+)\.")


def temporary_prefix(name: str) -> str:
    """``.NAME.HOST-PID.``: the start of the name of a temporary (or staging folder) for ``NAME``,
    telling a later writer which process made it."""
    return f".{name}.{_HOST}-{os.getpid()}."


def _process_alive(pid: int) -> bool:
    """False when no process ``pid`` runs here (or only its zombie: killed, not yet reaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists but is another user's, or cannot tell: alive
        return True
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return True
    return state not in ("Z", "X")


def is_stale(entry: Path, name: str, older_than_s: float = STALE_AFTER_S, now: float | None = None) -> bool:
    """True when the temporary ``entry`` (``.NAME.*``) of ``name`` was left by a process that is gone.

    Its writer is gone when the name carries this host and a pid that no longer runs (a writer
    killed with SIGKILL: removed at the next write, however recent), or when it is older than
    ``older_than_s`` (temporaries of another host, or without a pid in their name). The pid
    rule, not "older than this process's start": a concurrent writer that started first is alive
    and its temporary must stay; a reused pid only keeps a stale one until the age rule."""
    m = _OWNER.match(entry.name[len(name) + 2:])
    if m and m["host"] == _HOST and int(m["pid"]) != os.getpid() and not _process_alive(int(m["pid"])):
        return True
    return (time.time() if now is None else now) - entry.stat().st_mtime > older_than_s


def remove_stale_temporaries(path: Path, older_than_s: float = STALE_AFTER_S) -> int:
    """Delete temporaries of :func:`atomic_write` for ``path`` that a killed process left behind
    (``.NAME.*.tmp``, see :func:`is_stale`); returns how many were removed."""
    removed = 0
    now = time.time()
    for t in path.parent.glob(f".{path.name}.*.tmp"):
        try:
            if is_stale(t, path.name, older_than_s, now):
                t.unlink()
                removed += 1
        except OSError:  # raced with another writer, or not ours to remove: leave it
            pass
    return removed
