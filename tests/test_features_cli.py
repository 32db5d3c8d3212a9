"""``visslam features``: feature statistics of several files side by side, pixel errors against
the truth, plots (with one image and its tracks), one-line errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from frontend_synth import plane_depth_m, small_dataset, stereo_sequence, write_depth, write_folder
from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import main
from visslam.io.npz import save_dataset

ROOT = Path(__file__).resolve().parents[1]
SHAPE, N, DISPARITY, STEP = (240, 320), 6, 6.0, 2.0


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("features")
    gen = save_dataset(generate(override(load_scenario(ROOT / "scenarios" / "kitti03_like.toml"),
                                         trajectory__n_frames=60), seed=2), d / "gen.npz")
    bare = save_dataset(small_dataset(N, "B", False, SHAPE, DISPARITY, STEP), d / "bare.npz")
    img = write_folder(d / "img", stereo_sequence(SHAPE, seed=31, disparity_px=DISPARITY, step_px=(STEP, 0.0),
                                                  n_frames=N))
    write_depth(img, N, SHAPE, plane_depth_m(DISPARITY))
    tracked = d / "tracked.npz"
    assert main(["track", str(bare), str(img), "-o", str(tracked), "-q"]) == 0
    return {"gen": gen, "bare": bare, "img": img, "tracked": tracked, "dir": d}


def table(text: str) -> dict[str, list[str]]:
    rows = {}
    for line in text.splitlines()[1:]:
        name, values = line[:22].strip(), line[22:].split()
        rows[name] = values
    return rows


def test_table_sets_files_side_by_side_and_recovers_simgen_noise(files, capsys):
    assert main(["features", str(files["gen"]), str(files["bare"]), "--labels", "sim,bare"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split() == ["sim", "bare"]
    rows = table(out)
    assert rows["frames"] == ["60", str(N)]
    assert rows["uL sigma px (inliers)"][1] == "no"  # "no truth" for the file without it
    assert 0.9 < float(rows["uL sigma px (inliers)"][0]) < 1.1  # kitti03_like: sigma_uL = 1 px
    assert 0.18 < float(rows["vL sigma px (inliers)"][0]) < 0.26  # sigma_vL = 0.22 px


@pytest.mark.slow
def test_plots_and_one_image_with_its_tracks(files, capsys, tmp_path):
    plots = tmp_path / "plots"
    assert main(["features", str(files["tracked"]), str(files["gen"]), "--plots", str(plots),
                 "--images", str(files["img"]), "--frame", "3"]) == 0
    err = capsys.readouterr().err
    for name in ("feature_errors.png", "feature_tracks.png", "feature_image.png"):
        assert (plots / name).stat().st_size > 5000 and name in err


@pytest.mark.parametrize("extra,needle", [
    (["--labels", "a"], "--labels"),
    (["--frame", "2"], "--frame"),
    (["--images", "IMG"], "--images"),
    (["--images", "IMG", "--plots", "PLOTS", "--frame", "99"], "--frame 99"),
    (["--images", "NOWHERE", "--plots", "PLOTS"], "NOWHERE"),
])
def test_bad_options_are_one_line_and_write_nothing(files, capsys, tmp_path, extra, needle):
    extra = [str(files["img"]) if a == "IMG" else str(tmp_path / "plots") if a == "PLOTS" else
             str(tmp_path / "nowhere") if a == "NOWHERE" else a for a in extra]
    assert main(["features", str(files["tracked"]), str(files["gen"])] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err and needle.lower() in err.lower(), err
    assert not (tmp_path / "plots").exists()
