"""``--filter`` on the command line and in config files: run, eval and bench name the variant,
and a results file remembers it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import main
from visslam.io.npz import save_dataset
from visslam.io.results import load_result

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    return save_dataset(generate(override(load_scenario(SCENARIO), trajectory__n_frames=60), seed=4), d / "gen.npz")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["ekf", "fej", "inekf"])
def test_run_and_eval_name_the_filter(gen, tmp_path, capsys, name):
    out = tmp_path / name
    assert main(["run", str(gen), "--filter", name, "--out", str(out), "--fix-extrinsic", "none", "--quiet"]) == 0
    assert f"filter {name}, landmarks inverse_depth:" in capsys.readouterr().out
    r = load_result(out / "results.npz")
    assert r.info["filter"] == name and r.info["covariance_update"] == "symmetric"
    assert r.info["landmark_chart"] == "inverse_depth"
    ok = r.landmark_initialized
    assert np.isfinite(r.landmark_chart_coordinates[ok]).all() and np.isfinite(r.landmark_anchors[ok]).all()
    assert main(["eval", str(out), "--truth", str(gen), "--no-plots"]) == 0
    out = capsys.readouterr().out
    assert f"mode slam, filter {name}," in out and "lm (chart)" in out


@pytest.mark.slow
def test_default_filter_is_the_invariant_ekf(gen, tmp_path, capsys):
    assert main(["run", str(gen), "--out", str(tmp_path / "d"), "--fix-extrinsic", "none", "--quiet"]) == 0
    assert load_result(tmp_path / "d" / "results.npz").info["filter"] == "inekf"


@pytest.mark.slow
def test_config_file_chooses_the_filter_and_the_flag_wins(gen, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[filter]\nvariant = "fej"\ncovariance_update = "joseph"\n')
    assert main(["run", str(gen), "--config", str(cfg), "--out", str(tmp_path / "a"), "--quiet"]) == 0
    info = load_result(tmp_path / "a" / "results.npz").info
    assert info["filter"] == "fej" and info["covariance_update"] == "joseph"
    assert main(["run", str(gen), "--config", str(cfg), "--filter", "ekf", "--out", str(tmp_path / "b"), "--quiet"]) == 0
    assert load_result(tmp_path / "b" / "results.npz").info["filter"] == "ekf"


def test_bad_variant_in_config_is_one_line(gen, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[filter]\nvariant = "ukf"\n')
    assert main(["run", str(gen), "--config", str(cfg), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "c.toml" in err and "ukf" in err


@pytest.mark.parametrize("command", ["run", "bench"])
def test_the_old_name_iekf_is_refused_with_a_one_line_hint(gen, tmp_path, capsys, command):
    with pytest.raises(SystemExit) as exc:
        main([command, str(gen), "--filter", "iekf"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "iekf was renamed inekf (the invariant EKF" in err
    cfg = tmp_path / "old.toml"
    cfg.write_text('[filter]\nvariant = "iekf"\n')
    assert main(["run", str(gen), "--config", str(cfg), "--quiet", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "old.toml" in err and "renamed inekf" in err
    assert not (tmp_path / "o").exists()


def test_a_results_file_written_with_the_old_name_reads_as_inekf(gen, tmp_path, capsys):
    from dataclasses import replace

    from visslam.io.results import save_result

    assert main(["run", str(gen), "--out", str(tmp_path / "d"), "--fix-extrinsic", "none", "--quiet"]) == 0
    r = load_result(tmp_path / "d" / "results.npz")
    old = save_result(replace(r, info={**r.info, "filter": "iekf"}), tmp_path / "old.npz")  # as main wrote it
    info = load_result(old).info
    assert info["filter"] == "inekf" and info["filter_as_written"] == "iekf"
    assert "filter_as_written" not in r.info  # the companion: a current file is read as written


def test_every_variant_declares_its_charts_and_refuses_others():
    from visslam.errors import ConfigError
    from visslam.filter.charts import CHARTS
    from visslam.filter.variants import VARIANTS, get_variant

    for name, cls in VARIANTS.items():
        assert cls.charts and set(cls.charts) <= set(CHARTS)
        for chart in cls.charts:
            assert isinstance(get_variant(name, chart), cls)  # one class per registry name
    with pytest.raises(ConfigError, match="supports the landmark charts"):
        get_variant("ekf", "polar")


def test_bench_and_non_slam_note(gen, capsys):
    assert main(["bench", str(gen), "--filter", "fej", "--repeats", "1", "--fix-extrinsic", "none"]) == 0
    assert "gen.npz" in capsys.readouterr().out
    assert main(["run", str(gen), "--mode", "predict", "--filter", "fej", "--quiet", "--fix-extrinsic", "none"]) == 0
    assert "no effect in predict mode" in capsys.readouterr().err


def test_no_note_when_no_filter_was_asked_for(gen, capsys):
    assert main(["run", str(gen), "--mode", "predict", "--quiet", "--fix-extrinsic", "none"]) == 0
    assert "no effect" not in capsys.readouterr().err


@pytest.mark.slow
def test_outlier_initialized_landmarks_are_the_ones_born_of_a_flagged_observation(tmp_path):
    """eval's 'lm clean' row leaves out exactly the landmarks whose initializing observation the
    ground truth flags as an outlier (checked against a plain loop over the observations); with
    the course's rule (``landmark_init`` immediate: the default two-view leaves no such landmark)."""
    from visslam.eval.run_eval import evaluate_run, outlier_initialized
    from visslam.filter.config import FilterConfig
    from visslam.filter.noise import from_dataset
    from visslam.filter.run import run_filter

    ds = generate(override(load_scenario(SCENARIO), trajectory__n_frames=120, camera__outlier_fraction=0.05), seed=2)
    gt = ds.ground_truth
    r = run_filter(ds, "slam", FilterConfig(noise=from_dataset(ds), landmark_init="immediate"))
    flagged = outlier_initialized(r, gt, ds.observations)
    obs = ds.observations
    expected = np.zeros_like(flagged)
    for q in range(len(obs)):
        j = obs.landmark[q]
        if r.landmark_init_frame[j] == obs.frame[q] and gt.outlier[q]:
            expected[j] = True
    assert expected.sum() > 0 and np.array_equal(flagged, expected)
    quantities = [c.quantity for c in evaluate_run(r, gt, observations=obs).checks]
    assert "lm clean" in quantities
    default = run_filter(ds, "slam", FilterConfig(noise=from_dataset(ds)))  # two-view: none of them is mapped
    assert not outlier_initialized(default, gt, obs).any()
    clean = generate(override(load_scenario(SCENARIO), trajectory__n_frames=120, camera__outlier_fraction=0.0), seed=2)
    rc = run_filter(clean, "slam", FilterConfig(noise=from_dataset(clean)))
    assert not outlier_initialized(rc, clean.ground_truth, clean.observations).any()
    assert "lm clean" not in [c.quantity for c in evaluate_run(rc, clean.ground_truth, observations=clean.observations).checks]
