"""Pytest plugin: the suite fails when it changed the git working tree it ran in.

Tests write only under ``tmp_path``. At session start this records ``git status`` of the work
tree holding the rootdir (untracked files one by one; files that ``.gitignore`` covers, such as
``__pycache__/`` and ``.pytest_cache/``, are not listed) with each listed file's size and mtime;
at the end a new, changed or removed entry fails the session, and the summary names the paths.
Outside a git checkout (or without git) it does nothing.

Loaded by ``tests/conftest.py``; ``-p worktree_guard`` loads it in another project (its test).
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

_KEY = pytest.StashKey[dict]()
_CHANGED = pytest.StashKey[list]()


def work_tree(start: Path) -> Path | None:
    """The top of the git work tree holding ``start``, or None (not a checkout, or no git)."""
    try:
        out = subprocess.run(["git", "-C", str(start), "rev-parse", "--show-toplevel"],
                             capture_output=True, text=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return Path(out.stdout.strip()) if out.returncode == 0 and out.stdout.strip() else None


def tree_state(top: Path) -> dict[str, tuple]:
    """``{path: (status, size, mtime_ns)}`` of every entry ``git status`` lists (a file already
    modified at the start is caught when it is written again)."""
    argv = ["git", "-C", str(top), "status", "--porcelain=v1", "-z", "--untracked-files=all", "--no-renames"]
    out = subprocess.run(argv, capture_output=True, check=True, timeout=300).stdout
    state = {}
    for entry in filter(None, out.decode("utf-8", "surrogateescape").split("\0")):
        status, path = entry[:2], entry[3:]
        try:
            st = os.lstat(top / path)
            state[path] = (status, st.st_size, st.st_mtime_ns)
        except OSError:
            state[path] = (status, None, None)
    return state


def changed_paths(before: dict[str, tuple], after: dict[str, tuple]) -> list[str]:
    """Lines ``"new: path"``, ``"changed: path"``, ``"restored: path"`` for the differences."""
    lines = []
    for path in sorted(before.keys() | after.keys()):
        if path not in before:
            status = after[path][0]
            what = "new (untracked)" if status == "??" else f"changed (git status {status.strip()})"
        elif path not in after:
            what = "back to its committed state or removed"
        elif before[path] != after[path]:
            what = "written again"
        else:
            continue
        lines.append(f"{what}: {path}")
    return lines


def pytest_sessionstart(session: pytest.Session) -> None:
    top = work_tree(session.config.rootpath)
    if top is None:
        return
    try:
        state = tree_state(top)
    except (OSError, subprocess.SubprocessError):  # git cannot read this checkout: nothing to compare
        return
    session.config.stash[_KEY] = {"top": top, "state": state}


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    start = session.config.stash.get(_KEY, None)
    if start is None:
        return
    lines = changed_paths(start["state"], tree_state(start["top"]))
    session.config.stash[_CHANGED] = lines
    if lines and session.exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    lines = config.stash.get(_CHANGED, [])
    if lines:
        top = config.stash[_KEY]["top"]
        terminalreporter.section("working tree changed by the tests", sep="=", red=True, bold=True)
        terminalreporter.line(f"tests must write only under tmp_path; in {top}:")
        for line in lines:
            terminalreporter.line(f"  {line}")
