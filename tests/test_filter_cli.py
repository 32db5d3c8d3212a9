"""``visslam run``: outputs (results npz, TUM, PNG), summary, and one-line errors (exit 2)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import main
from visslam.io.npz import save_dataset
from visslam.io.results import load_result, load_tum

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("data")
    ds = generate(override(load_scenario(SCENARIO), trajectory__n_frames=120), seed=4)
    gen = save_dataset(ds, d / "gen.npz")
    bare = save_dataset(replace(ds, ground_truth=None, noise=None, scenario_toml=None, seed=None), d / "bare.npz")
    return gen, bare, ds


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["predict", "mapping", "slam"])
def test_run_writes_outputs_and_summary(files, tmp_path, capsys, mode):
    gen, _, ds = files
    out = tmp_path / "out"
    assert main(["run", str(gen), "--mode", mode, "--out", str(out), "--fix-extrinsic", "none"]) == 0
    cap = capsys.readouterr()
    assert "ATE position RMSE" in cap.out and "frames/s" in cap.out and "landmarks mapped" in cap.out
    assert f"{mode} [" in cap.err  # progress bar on stderr
    r = load_result(out / "results.npz")
    assert r.mode == mode and r.world_T_imu.shape == (ds.n_frames, 4, 4)
    t, T = load_tum(out / "trajectory.tum")
    assert np.allclose(t, ds.timestamps_s) and np.allclose(T[:, :3, 3], r.world_T_imu[:, :3, 3], atol=1e-6)
    assert (out / "topview.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_run_mapping_with_true_poses_and_overrides(files, tmp_path, capsys):
    gen, _, _ = files
    cfg = tmp_path / "c.toml"
    cfg.write_text("[noise]\nsigma_pixel = 2.0\n[filter]\ngate_probability = 0.99\n")
    assert main(["run", str(gen), "--mode", "mapping", "--poses", "truth", "--config", str(cfg),
                 "--sigma-v", "0.1", "--quiet", "--out", str(tmp_path / "o")]) == 0
    r = load_result(tmp_path / "o" / "results.npz")
    assert "sigma_px=2 px" in r.info["noise"] and "sigma_v=0.1" in r.info["noise"]
    assert r.info["gate_probability"] == "0.99" and r.info["poses"] == "truth"
    cap = capsys.readouterr()
    assert "auto" in cap.err  # the auto extrinsic decision is reported
    assert float(r.info["fix_extrinsic_s"]) > 0 and "check took" in cap.out  # timed apart from the filter


@pytest.mark.parametrize("args,needle", [
    (["run", "{tmp}/missing.npz"], "missing.npz"),
    (["run", "{bare}", "--mode", "mapping", "--poses", "truth", "--out", "{tmp}/never"], "ground truth"),
    (["run", "{gen}", "--mode", "slam", "--poses", "truth"], "--poses"),
    (["run", "{gen}", "--config", "{tmp}/nope.toml"], "nope.toml"),
    (["run", "{gen}", "--sigma-px", "0"], "--sigma-px"),
    (["run", "{gen}", "--sigma-px", "1,2"], "--sigma-px"),
    (["run", "{gen}", "--gate-probability", "1.5"], "--gate-probability"),
    (["run", "{tmp}/junk.npz"], "junk.npz"),
    (["run", "{gen}", "--config", "{tmp}/syntax.toml"], "syntax.toml"),
    (["run", "{gen}", "--config", "{tmp}/binary.toml"], "binary.toml: not a valid TOML file"),
    (["run", "{gen}", "--config", "{tmp}/unknown_noise.toml"], "sigma_q"),
    (["run", "{gen}", "--config", "{tmp}/unknown_option.toml"], "gate"),
    (["run", "{gen}", "--config", "{tmp}/unknown_table.toml"], "extra"),
    (["run", "{gen}", "--config", "{tmp}/quoted.toml"], "quoted.toml: gate_probability must be a number"),
    (["run", "{gen}", "--config", "{tmp}/short_sigma.toml"], "short_sigma.toml"),
    (["run", "{gen}", "--sigma-w", "1,2"], "--sigma-w"),
    (["run", "{gen}", "--sigma-v", "x"], "--sigma-v"),
    (["run", "{gen}", "--out", "{tmp}/junk.npz/sub"], "cannot write there"),
    (["run", "{gen}", "--out", "{tmp}/junk.npz"], "not a directory"),
])
def test_bad_input_is_one_line_exit_2(files, tmp_path, capsys, args, needle):
    gen, bare, _ = files
    (tmp_path / "junk.npz").write_text("not an npz")
    (tmp_path / "binary.toml").write_bytes(b"\xff\xfe[noise]\n")
    for name, text in [("syntax", "[noise\n"), ("unknown_noise", "[noise]\nsigma_q = 1\n"),
                       ("unknown_option", "[filter]\ngate = 0.9\n"), ("unknown_table", "[extra]\n"),
                       ("quoted", "[filter]\ngate_probability = '0.9'\n"),
                       ("short_sigma", "[noise]\nsigma_pixel = [1, 2]\n")]:
        (tmp_path / f"{name}.toml").write_text(text)
    argv = [a.format(tmp=tmp_path, gen=gen, bare=bare) for a in args] + ["--quiet"]
    if needle.startswith(("--sigma-v", "--gate-probability")):  # argparse's own error: exit 2 as well
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
    else:
        assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "Traceback" not in err
    assert len(err.splitlines()) == 1 or needle.startswith("--")  # argparse adds its usage lines
    assert (tmp_path / "junk.npz").read_text() == "not an npz"  # nothing overwritten
    assert not (tmp_path / "never").exists()  # no output folder for a run that cannot start


@pytest.mark.slow
def test_bad_config_leaves_previous_outputs_untouched(files, tmp_path, capsys):
    gen, _, _ = files
    out = tmp_path / "out"
    assert main(["run", str(gen), "--mode", "predict", "--quiet", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["run", str(gen), "--quiet", "--out", str(out), "--sigma-px", "0"]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_progress_on_a_non_terminal_is_a_few_plain_lines(files, capsys):
    gen, _, _ = files
    assert main(["run", str(gen), "--fix-extrinsic", "none"]) == 0
    cap = capsys.readouterr()  # captured stderr is not a TTY
    bar = [line for line in cap.err.splitlines() if line.startswith("slam [")]
    assert 2 <= len(bar) <= 12 and "\r" not in cap.err and bar[-1].split()[2].startswith("120/120")
    assert "slam [" not in cap.out and "frames/s" in cap.out  # the summary goes to stdout, the bar to stderr


@pytest.mark.slow
def test_bench_prints_figures(files, capsys):
    gen, _, ds = files
    assert main(["bench", str(gen), "--repeats", "2", "--fix-extrinsic", "none"]) == 0
    out = capsys.readouterr().out
    assert "ms/frame" in out and "RT x" in out and "peak RSS MB" in out
    row = next(line for line in out.splitlines() if line.startswith("gen.npz")).split()
    assert int(row[1]) == ds.n_frames and float(row[4]) > 0  # frames, median wall time


def test_bench_bad_repeats(files, capsys):
    with pytest.raises(SystemExit) as exc:  # argparse's own error names the flag
        main(["bench", str(files[0]), "--repeats", "0"])
    assert exc.value.code == 2 and "--repeats" in capsys.readouterr().err
