"""A set of output files committed as one unit: a reader sees the old set or the new one, never a mix.

The files are written into a hidden staging folder beside the target (same file system), then
the staging folder and the target are exchanged with one ``renameat2(RENAME_EXCHANGE)`` call
(Linux 3.15+). Where that call is missing, two renames are used and the target is absent, never
mixed, for the moment between them. Files in the target that are not produced by visslam (a
user's notes) are carried over into the new set; products of the old run (its plots) are not,
since they would describe a run that no longer is there.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from visslam.io.atomic import STALE_AFTER_S, is_stale, temporary_prefix

_STAGING_SUFFIX = ".partial"
_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths; False when the system call is not available."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    rc = renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (22, 38, 95):  # EINVAL, ENOSYS, EOPNOTSUPP: the file system cannot exchange
        return False
    raise OSError(err, os.strerror(err), str(b))


def remove_stale_staging(target: Path, older_than_s: float = STALE_AFTER_S) -> int:
    """Delete staging folders of ``target`` that a killed process left (see ``atomic.is_stale``)."""
    removed = 0
    now = time.time()
    for d in target.parent.glob(f".{target.name}.*{_STAGING_SUFFIX}"):
        try:
            if d.is_dir() and is_stale(d, target.name, older_than_s, now):
                shutil.rmtree(d)
                removed += 1
        except OSError:  # not ours, or raced with another writer: leave it
            pass
    return removed


def _staging_folder(target: Path) -> Path:
    """A new hidden folder beside ``target`` named for this process (``.NAME.HOST-PID.*.partial``)."""
    prefix = temporary_prefix(target.name)
    return Path(tempfile.mkdtemp(prefix=prefix, suffix=_STAGING_SUFFIX, dir=target.parent))


def commit_output_set(target: Path, write: Callable[[Path], None], owned_names: Iterable[str]) -> Path:
    """Write a set of files with ``write(staging_dir)`` and put them in ``target`` as one unit.

    Parameters
    ----------
    target : the output folder (created when missing; an existing one is replaced as a whole)
    write : writes every file of the set into the folder it is given
    owned_names : names visslam writes into ``target`` (this set and derived products such as
        plots); an existing ``target``'s other entries are carried over into the new set

    Returns
    -------
    ``target``. On any exception (or interrupt) the staging folder is removed and ``target`` is
    unchanged.
    """
    target = Path(target).resolve()  # a symlinked folder is replaced where it points
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(target)
    owned = set(owned_names)
    staging = _staging_folder(target)
    try:
        os.chmod(staging, 0o777 & ~_umask())
        write(staging)
        if not target.exists():
            os.rename(staging, target)
            return target
        kept = [e for e in target.iterdir() if e.name not in owned and not (staging / e.name).exists()]
        kept_dirs = [e.name for e in kept if e.is_dir() and not e.is_symlink()]
        for entry in kept:
            if entry.name not in kept_dirs:
                _link_or_copy(entry, staging / entry.name)
        if _exchange(staging, target):
            # staging now holds the old set; the user's folders (not hard-linkable) move over
            for name in kept_dirs:
                os.rename(staging / name, target / name)
            shutil.rmtree(staging)
            return target
        for name in kept_dirs:  # no exchange: carry folders over, then two renames
            os.rename(target / name, staging / name)
        old = _staging_folder(target)
        os.rename(target, old / target.name)
        os.rename(staging, target)
        shutil.rmtree(old, ignore_errors=True)
        return target
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:  # a file system without hard links
        shutil.copy2(src, dst)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
