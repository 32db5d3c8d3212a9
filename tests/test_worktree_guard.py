"""The working-tree guard (tests/worktree_guard.py) catches a test that writes into the checkout:
an inner pytest session in a throw-away git repository, once clean and once with stray writes."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git not installed")


def git(repo: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@example.invalid", *args],
                   check=True, capture_output=True)


@pytest.fixture
def repo(tmp_path) -> Path:
    r = tmp_path / "repo"
    r.mkdir()
    git(r, "init", "-q")
    (r / ".gitignore").write_text("__pycache__/\nbuild/\n")
    (r / "tracked.txt").write_text("committed\n")
    (r / "dirty.txt").write_text("committed\n")
    git(r, "add", ".")
    git(r, "commit", "-q", "-m", "init")
    (r / "dirty.txt").write_text("modified before the session\n")  # a developer's edit: not the suite's
    return r


def inner_session(repo: Path, body: str) -> subprocess.CompletedProcess:
    (repo / "test_inner.py").write_text(body)
    git(repo, "add", "test_inner.py")
    git(repo, "commit", "-q", "-m", "test")
    path = os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")]))
    env = os.environ | {"PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1", "PYTHONPATH": path}  # only the guard
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "worktree_guard", "test_inner.py"],
                          cwd=repo, env=env, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_a_suite_writing_only_under_tmp_path_and_ignored_folders_passes(repo):
    r = inner_session(repo, "import os\n"
                            "def test_clean(tmp_path):\n"
                            "    (tmp_path / 'x.txt').write_text('x')\n"
                            "    os.makedirs('build', exist_ok=True)\n"
                            "    open('build/out.npz', 'w').write('ignored by .gitignore')\n")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "working tree changed" not in r.stdout
    assert (repo / ".pytest_cache").is_dir()  # pytest's own cache does not trip it


@pytest.mark.slow
def test_a_stray_file_or_a_rewritten_file_fails_the_session_and_is_named(repo):
    r = inner_session(repo, "def test_passes_but_writes_into_the_checkout():\n"
                            "    open('stray.png', 'w').write('x')\n"
                            "    open('tracked.txt', 'a').write('more\\n')\n"
                            "    open('dirty.txt', 'a').write('and again\\n')\n")
    assert r.returncode == 1, r.stdout + r.stderr
    assert "1 passed" in r.stdout and "working tree changed by the tests" in r.stdout
    named = r.stdout.split("working tree changed by the tests", 1)[1]
    assert "new (untracked): stray.png" in named
    assert "changed (git status M): tracked.txt" in named
    assert "written again: dirty.txt" in named
