"""Monte Carlo runner and CLI: seeds, reproducibility across executors, outputs, errors."""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

import visslam.eval.montecarlo as mcmod
from visslam.cli.main import main
from visslam.errors import ConfigError
from visslam.eval.montecarlo import run_montecarlo, run_seeds, scenario_seed

DATA = Path(__file__).resolve().parent / "data"
PREDICT = DATA / "mc_predict.toml"

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def test_run_seeds_are_reproducible_and_distinct():
    a, b = run_seeds(11, 50), run_seeds(11, 50)
    assert a == b and len(set(a)) == 50 and all(0 <= s < 2**63 for s in a)
    assert run_seeds(12, 5) != a[:5]
    assert run_seeds(11, 5) == a[:5]  # a longer study extends a shorter one
    assert scenario_seed(PREDICT) == 11


@pytest.mark.slow
def test_process_pool_gives_identical_results_to_in_process():
    one = run_montecarlo(PREDICT, 4, "predict", workers=1, progress=False)
    two = run_montecarlo(PREDICT, 4, "predict", workers=2, progress=False)
    np.testing.assert_array_equal(one.seeds, two.seeds)
    np.testing.assert_array_equal(one.pose_nees, two.pose_nees)
    np.testing.assert_array_equal(one.ate_position_m, two.ate_position_m)
    assert len(set(one.ate_position_m)) == 4  # runs really differ


def test_map_seed_is_the_scenario_seed_unless_redrawn(monkeypatch):
    real = mcmod.find_generator()
    calls = []

    def recording(name=None):
        def generate(path, *, seed, map_seed=None):
            calls.append((seed, map_seed))
            return real(path, seed=seed, map_seed=map_seed)
        return generate

    monkeypatch.setattr(mcmod, "find_generator", recording)
    fixed = run_montecarlo(PREDICT, 2, "predict", workers=1, progress=False)
    assert calls == [(s, 11) for s in fixed.seeds]
    calls.clear()
    redrawn = run_montecarlo(PREDICT, 2, "predict", workers=1, progress=False, redraw_map=True)
    assert calls == [(s, None) for s in redrawn.seeds] and redrawn.map_seed is None


@pytest.mark.slow
def test_dask_local_cluster_matches_local_processes():
    pytest.importorskip("dask.distributed")
    local = run_montecarlo(PREDICT, 3, "predict", workers=1, progress=False)
    dask = run_montecarlo(PREDICT, 3, "predict", workers=1, progress=False, dask="local")
    np.testing.assert_array_equal(local.pose_nees, dask.pose_nees)


def test_missing_generator_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(mcmod, "entry_points", lambda group: [])
    with pytest.raises(ConfigError, match="no dataset generator installed"):
        run_montecarlo(PREDICT, 2, "predict", workers=1, progress=False)


@pytest.mark.slow
def test_cli_writes_npz_plots_and_table(tmp_path, capsys):
    out = tmp_path / "mc.npz"
    code = main(["montecarlo", str(PREDICT), "--runs", "3", "--mode", "predict", "--workers", "1",
                 "--out", str(out), "--plots", str(tmp_path), "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "ATE position" in text and "ATE rotation" in text and "RPE 10 m trans" in text and "ANEES" in text
    # predict: one row per pose block, each with its ANEES, interval and verdict
    rows = re.findall(r"^(pose|position|rotation) +\d+ +3 +[\d.]+ +\[ *[\d.]+, *[\d.]+\] +\S+ +"
                      r"(consistent|optimistic|pessimistic)", text, re.MULTILINE)
    assert [r[0] for r in rows] == ["pose", "position", "rotation"]
    with np.load(out, allow_pickle=False) as z:
        assert z["pose_nees"].shape == (3, 3, 200)
        assert list(z["check_quantity"]) == ["pose", "position", "rotation"]
        assert str(z["mode"]) == "predict"
    assert (tmp_path / "mc_predict_predict_3runs_anees.png").stat().st_size > 1000
    assert not list(tmp_path.glob(".*"))


@pytest.mark.parametrize("argv,needle", [
    (["montecarlo", "nowhere.toml", "--runs", "2", "--mode", "slam"], "nowhere.toml"),
    (["montecarlo", str(PREDICT), "--runs", "2", "--mode", "predict", "--config", "nope.toml"], "nope.toml"),
])
def test_cli_bad_input_one_line(argv, needle, capsys):
    assert main(argv + ["--workers", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_bad_scenario_seed_names_the_field(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text("seed = -3\n")
    with pytest.raises(ConfigError, match="'seed'"):
        scenario_seed(p)


@pytest.mark.slow
def test_a_failing_run_in_a_worker_is_one_line_naming_the_field(tmp_path, capsys, monkeypatch):
    """A generator without a validate hook: the scenario fails in the workers, as one line."""
    import simgen.plugin

    monkeypatch.delattr(simgen.plugin.generate, "validate")
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = 1\n[trajectory]\nn_frames = -5\n")
    assert main(["montecarlo", str(bad), "--runs", "3", "--mode", "predict", "--workers", "2",
                 "--no-progress", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "n_frames" in err and "run " in err
    assert not (tmp_path / "x.npz").exists()


def test_a_malformed_scenario_fails_before_any_worker_starts(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = 1\n[trajectory]\nn_frams = 5\n")
    assert main(["montecarlo", str(bad), "--runs", "3", "--mode", "predict", "--workers", "2",
                 "--no-progress", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "did you mean 'n_frames'" in err and "run " not in err


def test_missing_dask_is_one_line(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails as if not installed
    assert main(["montecarlo", str(PREDICT), "--runs", "2", "--mode", "predict", "--dask", "local",
                 "--no-progress", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "visslam[dask]" in err
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.slow
def test_failing_run_on_dask_is_one_line_without_worker_log(tmp_path, capfd):
    pytest.importorskip("dask.distributed")
    bad = tmp_path / "bad.toml"
    bad.write_text("seed = 1\n[trajectory]\nbogus = 5\n")
    assert main(["montecarlo", str(bad), "--runs", "2", "--mode", "predict", "--dask", "local", "--workers", "1",
                 "--no-progress", "--out", str(tmp_path / "x.npz")]) == 2
    err = capfd.readouterr().err  # fd level: the worker processes' logging too
    assert err.count("\n") == 1 and "bogus" in err and "Traceback" not in err


@pytest.mark.parametrize("where", ["out_is_dir", "out_under_a_file", "plots_under_a_file"])
def test_unwritable_outputs_fail_before_the_study(tmp_path, capsys, monkeypatch, where):
    def must_not_run(*args, **kwargs):
        raise AssertionError("the study started although its outputs cannot be written")

    monkeypatch.setattr(mcmod, "run_montecarlo", must_not_run)
    (tmp_path / "afile").write_text("x")
    argv = ["montecarlo", str(PREDICT), "--runs", "2", "--mode", "predict", "--workers", "1", "--no-progress"]
    argv += {"out_is_dir": ["--out", str(tmp_path)],
             "out_under_a_file": ["--out", str(tmp_path / "afile" / "x.npz")],
             "plots_under_a_file": ["--out", str(tmp_path / "x.npz"), "--plots", str(tmp_path / "afile" / "p")]}[where]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("afile" in err or "is a directory" in err)


def test_fixed_map_is_shared_by_runs_and_redrawn_map_is_not():
    generate = mcmod.find_generator()
    seeds = run_seeds(scenario_seed(PREDICT), 2)

    def points(seed, map_seed):
        ds = generate(str(PREDICT), seed=seed, map_seed=map_seed)
        return ds, {tuple(np.round(m, 9)) for m in ds.ground_truth.m_world}

    a, pa = points(seeds[0], 11)
    b, pb = points(seeds[1], 11)
    _, pc = points(seeds[1], None)
    assert len(pa & pb) > 0.5 * min(len(pa), len(pb))  # same map, other tracks
    assert not pa & pc  # a redrawn map shares no landmark
    # noise streams differ per run although the map and the true trajectory are the same
    np.testing.assert_array_equal(a.ground_truth.world_T_imu, b.ground_truth.world_T_imu)
    assert not np.array_equal(a.linear_velocity_imu, b.linear_velocity_imu)
