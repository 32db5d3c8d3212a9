"""The simgen command line and the visslam.generators plugin."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pytest

from simgen import plugin
from simgen.cli import main
from simgen.generate import generate
from simgen.preview import draw_preview
from simgen.scenario import load_scenario, override
from visslam.io.npz import load_dataset

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def small(tmp_path) -> Path:
    text = (ROOT / "scenarios/loop_small.toml").read_text().replace("n_frames = 400", "n_frames = 60")
    p = tmp_path / "small.toml"
    p.write_text(text)
    return p


def test_generate_writes_a_loadable_file_in_either_format(small, tmp_path, capsys):
    for fmt in ("a", "b"):
        out = tmp_path / f"out_{fmt}.npz"
        assert main(["generate", str(small), "-o", str(out), "--seed", "9", "--format", fmt]) == 0
        d = load_dataset(out)
        assert d.format == fmt.upper() and d.seed == 9 and d.n_frames == 60
        assert d.scenario_toml == small.read_text()
    captured = capsys.readouterr()
    assert "100%" in captured.err  # the progress bar goes to stderr
    assert captured.err.endswith("\n"), "the bar's line must end so later output starts a new line"
    assert "60 frames" in captured.out
    assert main(["generate", str(small), "-o", str(tmp_path / "q.npz"), "-q"]) == 0
    assert capsys.readouterr().err == ""


def test_visslam_info_reads_the_generated_file(small, tmp_path, capsys):
    from visslam.cli.main import main as visslam_main

    out = tmp_path / "x.npz"
    assert main(["generate", str(small), "-o", str(out), "-q", "--format", "a"]) == 0
    capsys.readouterr()
    assert visslam_main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    d = load_dataset(out)
    fields = {line[:16].strip(): line[16:].strip() for line in text.splitlines()}  # "name    value"
    assert fields["format"].startswith("A") and fields["frames N"] == "60"
    assert fields["landmarks M"] == str(d.n_landmarks) and fields["observations"] == str(len(d.observations))
    assert fields["ground truth"] == "yes"


def test_an_error_mid_generation_starts_its_own_line(tmp_path, capsys):
    (tmp_path / "junk.stl").write_bytes(b"this is not a mesh")
    (tmp_path / "s.toml").write_text('[landmarks]\nmesh_file = "junk.stl"\n[trajectory]\nn_frames = 5\n')
    assert main(["generate", str(tmp_path / "s.toml"), "-o", str(tmp_path / "o.npz")]) == 2
    lines = capsys.readouterr().err.split("\n")
    assert "%" in lines[0] and lines[1].startswith("simgen generate: error: ") and "landmarks.mesh_file" in lines[1]
    assert lines[2:] == [""] and not (tmp_path / "o.npz").exists()


def test_errors_are_one_line_and_leave_existing_output_alone(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[camera]\nfx = 0\n")
    out = tmp_path / "keep.npz"
    out.write_bytes(b"precious")
    assert main(["generate", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "camera.fx" in err and "Traceback" not in err
    assert out.read_bytes() == b"precious"
    assert main(["generate", str(tmp_path / "nope.toml"), "-o", str(out)]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.parametrize(
    "text,needle",
    [
        ("[camera]\nfxx = 1.0\n", "field 'camera.fxx': unknown field (did you mean 'fx'?) (allowed in [camera]: fx, "),
        ('[camera]\nfx = "big"\n', "field 'camera.fx': must be a number in (0, 1000000], got 'big'"),
        (
            "[camera]\noutlier_fraction = 2.0\n",
            "field 'camera.outlier_fraction': must be a number in [0, 0.9]",
        ),
        ('[landmarks]\nmesh_file = "gone.ply"\n', "field 'landmarks.mesh_file': no such mesh file: "),
        ("not toml at all\n", "not valid TOML (Expected '=' after a key in a key/value pair (at line 1"),
    ],
)
@pytest.mark.parametrize("command", ["generate", "preview"])
def test_bad_scenario_files_give_one_line_and_exit_2(tmp_path, capsys, text, needle, command):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    out = tmp_path / ("o.npz" if command == "generate" else "o.png")
    assert main([command, str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"simgen {command}: error: {bad}: ") and needle in err, err
    assert err.count("\n") == 1 and not out.exists()


def test_map_seed_option_keeps_the_world(small, tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    assert main(["generate", str(small), "-o", str(a), "--seed", "1", "--map-seed", "6", "-q"]) == 0
    assert main(["generate", str(small), "-o", str(b), "--seed", "2", "--map-seed", "6", "-q"]) == 0
    da, db = load_dataset(a), load_dataset(b)
    np.testing.assert_array_equal(da.ground_truth.world_T_imu, db.ground_truth.world_T_imu)
    assert not np.array_equal(da.twists_imu, db.twists_imu)


@pytest.mark.parametrize(
    "argv,needle",
    [
        (
            ["generate", "{s}", "-o", "{d}/x.npz", "--map-seed", "-1"],
            "--map-seed: must be in [0, 9223372036854775807]",
        ),
        (
            ["generate", "{s}", "-o", "{d}/x.npz", "--seed", str(2**64)],
            "--seed: must be in [0, 9223372036854775807]",
        ),
        (["generate", "{s}", "-o", "{d}/x.npz", "--seed", "one"], "--seed: expected an integer"),
        (["preview", "{s}", "-o", "{d}/x.png", "--seed", "-2"], "--seed: must be in"),
        (["bench", "{s}", "--repeat", "0"], "--repeat: must be >= 1"),
    ],
)
def test_bad_options_are_one_line_exit_2(small, tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as info:
        main([a.format(s=small, d=tmp_path) for a in argv])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not (tmp_path / "x.npz").exists()


@pytest.mark.parametrize("command", ["generate", "preview"])
def test_an_output_that_is_a_directory_fails_before_any_work(small, tmp_path, capsys, command):
    assert main([command, str(small), "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a directory" in err and "%" not in err


@pytest.mark.slow
def test_preview_draws_a_png(small, tmp_path):
    out = tmp_path / "view.png"
    assert main(["preview", str(small), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_preview_shows_trajectory_landmarks_buildings_and_observation_density():
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    s = override(
        load_scenario(ROOT / "scenarios/urban_canyon.toml"), trajectory__n_frames=40, landmarks__extend_m=20.0
    )
    fig = draw_preview(s)
    try:
        ax = fig.axes[0]
        labels = {t.get_text() for t in ax.get_legend().get_texts()}
        assert {"trajectory", "landmarks", "buildings", "start", "end"} <= labels
        fig.canvas.draw()  # the colour bar is exactly as tall as the equal-aspect plot
        plot_box, bar_box = (a.get_position() for a in fig.axes[:2])
        assert abs(bar_box.height - plot_box.height) < 1e-6 and abs(bar_box.y0 - plot_box.y0) < 1e-6
        d = generate(s)
        hexbin = next(
            c for c in ax.collections if isinstance(c, PolyCollection) and c.get_array() is not None
        )
        assert hexbin.get_array().sum() == len(d.observations)  # every observation lands in a cell
        traj = next(line for line in ax.get_lines() if line.get_label() == "trajectory")
        np.testing.assert_allclose(traj.get_xydata(), d.ground_truth.world_T_imu[:, :2, 3])
    finally:
        plt.close(fig)


def test_plugin_matches_generate(small):
    a = plugin.generate(str(small), seed=3, map_seed=8)
    b = generate(load_scenario(small), 3, map_seed=8)
    np.testing.assert_array_equal(a.observations.z_px, b.observations.z_px)
    np.testing.assert_array_equal(a.twists_imu, b.twists_imu)


def test_plugin_is_registered_as_an_entry_point():
    try:
        importlib.metadata.distribution("visslam")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("visslam is not installed, so its entry points are not registered")
    eps = importlib.metadata.entry_points(group="visslam.generators")
    assert any(ep.name == "simgen" and ep.load() is plugin.generate for ep in eps)
