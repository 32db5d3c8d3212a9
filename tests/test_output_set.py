"""The run's output set is committed as one unit (visslam.io.output_set)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from visslam.io import output_set
from visslam.io.output_set import commit_output_set

OWNED = ("results.npz", "trajectory.tum", "topview.png", "nees.png")


def _writer(tag: str, fail_after: int | None = None):
    def write(folder):
        for i, name in enumerate(OWNED[:3]):
            if fail_after is not None and i == fail_after:
                raise KeyboardInterrupt  # an interrupt in the middle of the set
            (folder / name).write_text(f"{tag} {name}")
    return write


def _old_set(target):
    target.mkdir()
    for name in OWNED:
        (target / name).write_text(f"old {name}")
    (target / "notes.txt").write_text("mine")
    (target / "extra").mkdir()
    (target / "extra" / "a.txt").write_text("also mine")


@pytest.fixture(params=["exchange", "two renames"])
def mode(request, monkeypatch):
    if request.param == "two renames":
        monkeypatch.setattr(output_set, "_exchange", lambda a, b: False)
    return request.param


def test_a_new_folder_appears_only_with_the_whole_set(tmp_path, mode):
    target = tmp_path / "run"
    seen = []

    def write(folder):
        seen.append(target.exists())
        _writer("new")(folder)

    commit_output_set(target, write, OWNED)
    assert seen == [False]
    assert sorted(p.name for p in target.iterdir()) == sorted(OWNED[:3])
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no staging left


def test_a_rerun_replaces_the_set_keeps_user_files_and_drops_old_products(tmp_path, mode):
    target = tmp_path / "run"
    _old_set(target)
    during = []

    def write(folder):  # while the new set is written, a reader sees only the old one
        during.append({p.name: p.read_text() for p in target.iterdir() if p.is_file()})
        _writer("new")(folder)

    commit_output_set(target, write, OWNED)
    assert during[0]["results.npz"] == "old results.npz" and during[0]["topview.png"] == "old topview.png"
    assert {p.name: p.read_text() for p in target.iterdir() if p.is_file()} == {
        "results.npz": "new results.npz", "trajectory.tum": "new trajectory.tum",
        "topview.png": "new topview.png", "notes.txt": "mine"}
    assert (target / "extra" / "a.txt").read_text() == "also mine"  # the old run's nees.png is gone
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_an_interrupted_write_leaves_the_old_set_untouched(tmp_path, mode):
    target = tmp_path / "run"
    _old_set(target)
    before = {p.name: p.read_text() for p in target.iterdir() if p.is_file()}
    with pytest.raises(KeyboardInterrupt):
        commit_output_set(target, _writer("new", fail_after=1), OWNED)
    assert {p.name: p.read_text() for p in target.iterdir() if p.is_file()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_an_interrupted_first_write_creates_nothing(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        commit_output_set(tmp_path / "run", _writer("new", fail_after=2), OWNED)
    assert list(tmp_path.iterdir()) == []


def test_stale_staging_of_a_killed_writer_is_removed_on_the_next_commit(tmp_path):
    stale = tmp_path / ".run.abc.partial"
    stale.mkdir()
    (stale / "results.npz").write_text("half")
    fresh = tmp_path / ".run.def.partial"  # another writer's, in progress
    fresh.mkdir()
    old = time.time() - 7200
    os.utime(stale, (old, old))
    commit_output_set(tmp_path / "run", _writer("new"), OWNED)
    assert not stale.exists() and fresh.exists()


def test_staging_of_a_dead_writer_is_removed_at_once_and_a_live_writers_kept(tmp_path):
    """A staging folder names its writer (``.run.HOST-PID.*.partial``): one whose process is gone
    (killed with SIGKILL a moment ago) goes at the next commit, a live process's stays."""
    import subprocess
    import sys

    from visslam.io.atomic import temporary_prefix

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # reaped: its pid names no process
    mine = temporary_prefix("run")
    dead_dir = tmp_path / (mine.replace(f"-{os.getpid()}.", f"-{dead.pid}.") + "abc.partial")
    live_dir = tmp_path / (mine.replace(f"-{os.getpid()}.", f"-{os.getppid()}.") + "def.partial")
    for d in (dead_dir, live_dir):
        d.mkdir()
        (d / "results.npz").write_text("half")
    commit_output_set(tmp_path / "run", _writer("new"), OWNED)
    assert not dead_dir.exists() and live_dir.exists()


@pytest.mark.slow
def test_a_rerun_drops_the_old_runs_eval_plots_and_keeps_user_files(tmp_path, capsys):
    """The names a rerun drops as the old run's products are exactly what eval writes."""
    from simgen.generate import generate
    from simgen.scenario import load_scenario, override
    from visslam.cli.main import main
    from visslam.io.npz import save_dataset

    root = Path(__file__).resolve().parents[1]
    data = save_dataset(generate(override(load_scenario(root / "scenarios" / "kitti03_like.toml"),
                                          trajectory__n_frames=30), seed=1), tmp_path / "d.npz")
    run = ["run", str(data), "--mode", "slam", "-q", "-o", str(tmp_path / "run"), "--fix-extrinsic", "none"]
    assert main(run) == 0
    assert main(["eval", str(tmp_path / "run"), "--truth", str(data)]) == 0
    plots = {p.name for p in (tmp_path / "run").glob("*.png")} - {"topview.png"}
    assert plots  # eval wrote its plots beside the run
    (tmp_path / "run" / "notes.txt").write_text("mine")
    assert main(run) == 0
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["notes.txt", "results.npz", "topview.png",
                                                                    "trajectory.tum"]
