"""``visslam track``: complete course files (visslam's loader and a plain np.load reader),
layouts, ground truth from depth maps, determinism, and one-line errors with no output left."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from frontend_synth import plane_depth_m, small_dataset, stereo_sequence, write_depth, write_folder
from visslam.cli.main import main
from visslam.io.npz import load_dataset, save_dataset

SHAPE = (240, 320)
N = 6
DISPARITY, STEP = 6.0, 2.0

# the course's plain loader: np.load of the keys, shapes as in FORMAT.md
FORMAT_KEYS = {"B": ("imu_T_cam", "angular_velocity"), "A": ("cam_T_imu", "rotational_velocity")}


def course_load(path: Path, fmt: str) -> dict[str, np.ndarray]:
    extrinsic, angular = FORMAT_KEYS[fmt]
    with np.load(path) as data:  # allow_pickle is False by default
        out = {k: data[k] for k in ("time_stamps", "features", "linear_velocity", angular, "K", "b", extrinsic)}
    n = out["time_stamps"].shape[1]
    assert out["time_stamps"].shape == (1, n)
    assert out["features"].shape[0] == 4 and out["features"].shape[2] == n
    assert out["linear_velocity"].shape == (3, n) and out[angular].shape == (3, n)
    assert out["K"].shape == (3, 3) and out["b"].shape == () and out[extrinsic].shape == (4, 4)
    assert all(a.dtype == np.float64 for a in out.values())
    return out


@pytest.fixture(scope="module")
def pairs():
    return stereo_sequence(SHAPE, seed=31, disparity_px=DISPARITY, step_px=(STEP, 0.0), n_frames=N)


def make_case(root: Path, pairs, fmt: str = "B", truth: bool = False, depth: bool = False,
              layout: tuple[str, str] = ("left", "right"), colour: bool = False, digits: int = 6
              ) -> tuple[Path, Path]:
    ds_path = save_dataset(small_dataset(N, fmt, truth, SHAPE, DISPARITY, STEP), root / "ds.npz", format=fmt)
    img = write_folder(root / "img", pairs, layout=layout, colour=colour, digits=digits)
    if depth:
        write_depth(img, N, SHAPE, plane_depth_m(DISPARITY))
    return ds_path, img


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") or p.name == "out.npz")


@pytest.mark.parametrize("fmt", ["A", "B"])
def test_output_is_a_complete_course_file(tmp_path, pairs, capsys, fmt):
    ds_path, img = make_case(tmp_path, pairs, fmt=fmt, truth=True)
    out = tmp_path / "out.npz"
    assert main(["track", str(ds_path), str(img), "-o", str(out), "-q"]) == 0
    text = capsys.readouterr().out
    assert "ground truth dropped" in text and f"wrote {out}" in text
    ds_in, ds = load_dataset(ds_path), load_dataset(out)  # visslam's validation
    assert ds.format == fmt and ds.n_frames == N
    assert ds.ground_truth is None  # no depth maps: the old columns' truth cannot be carried over
    assert ds.n_landmarks > 100 and len(ds.observations) > 5 * 100
    for a, b in ((ds.timestamps_s, ds_in.timestamps_s), (ds.linear_velocity_imu, ds_in.linear_velocity_imu),
                 (ds.angular_velocity_imu, ds_in.angular_velocity_imu), (ds.camera.K, ds_in.camera.K),
                 (ds.camera.imu_T_cam, ds_in.camera.imu_T_cam)):
        assert np.array_equal(a, b)
    assert ds.camera.baseline_m == ds_in.camera.baseline_m
    assert np.array_equal(ds.noise.sigma_linear_velocity, ds_in.noise.sigma_linear_velocity)
    assert ds.seed == ds_in.seed and ds.scenario_toml == ds_in.scenario_toml
    plain = course_load(out, fmt)
    assert np.array_equal(plain["features"], ds.observations.to_dense())
    d = plain["features"][0] - plain["features"][2]
    seen = plain["features"][0] != -1
    assert abs(np.median(d[seen]) - DISPARITY) < 0.1


@pytest.mark.slow
def test_output_runs_through_the_filter(tmp_path, pairs, capsys):
    ds_path, img = make_case(tmp_path, pairs)
    out = tmp_path / "out.npz"
    assert main(["track", str(ds_path), str(img), "-o", str(out), "-q"]) == 0
    assert main(["run", str(out), "--mode", "slam", "-q", "--fix-extrinsic", "none"]) == 0
    assert "landmarks mapped" in capsys.readouterr().out


def test_depth_maps_give_ground_truth_for_the_new_columns(tmp_path, pairs, capsys):
    ds_path, img = make_case(tmp_path, pairs, truth=True, depth=True)
    out = tmp_path / "out.npz"
    assert main(["track", str(ds_path), str(img), "-o", str(out), "-q"]) == 0
    assert "recomputed for the new columns from the depth maps" in capsys.readouterr().out
    ds = load_dataset(out)
    gt = ds.ground_truth
    assert gt.m_world.shape == (ds.n_landmarks, 3)
    assert np.array_equal(gt.world_T_imu, load_dataset(ds_path).ground_truth.world_T_imu)
    # every landmark lies on the plane: optical depth = the plane's, in the first camera
    cam_T_world = np.linalg.inv(gt.world_T_imu[0] @ ds.camera.imu_T_cam)
    depth = (gt.m_world @ cam_T_world[:3, :3].T + cam_T_world[:3, 3])[:, 2]
    assert np.allclose(depth, plane_depth_m(DISPARITY), atol=1e-6)
    # the images are exact, so the true landmarks reproject onto the tracks: no outliers
    assert gt.outlier.mean() < 0.02
    assert np.all(ds.noise.sigma_pixel < 0.1)


@pytest.mark.slow
def test_same_input_gives_identical_arrays(tmp_path, pairs):
    ds_path, img = make_case(tmp_path, pairs, truth=True, depth=True)
    outs = [tmp_path / "a.npz", tmp_path / "b.npz"]
    for o in outs:
        assert main(["track", str(ds_path), str(img), "-o", str(o), "-q"]) == 0
    with np.load(outs[0]) as a, np.load(outs[1]) as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert np.array_equal(a[k], b[k]), k


@pytest.mark.slow
@pytest.mark.parametrize("layout,colour,digits", [(("image_0", "image_1"), False, 6), (("image_2", "image_3"), True, 6),
                                                  (("image_00/data", "image_01/data"), False, 10)])
def test_kitti_layouts_are_read(tmp_path, pairs, capsys, layout, colour, digits):
    ds_path, img = make_case(tmp_path, pairs, layout=layout, colour=colour, digits=digits)
    out = tmp_path / "out.npz"
    assert main(["track", str(ds_path), str(img), "-o", str(out), "-q"]) == 0
    reference = tmp_path / "ref"
    reference.mkdir()
    _, img_ref = make_case(reference, pairs)
    assert main(["track", str(ds_path), str(img_ref), "-o", str(reference / "out.npz"), "-q"]) == 0
    # colour PNGs of grey images convert back to the same grey: the same tracks
    assert np.array_equal(load_dataset(out).observations.z_px, load_dataset(reference / "out.npz").observations.z_px)


def test_frames_option_writes_the_range(tmp_path, pairs, capsys):
    ds_path = save_dataset(small_dataset(N + 4, "B", True, SHAPE, DISPARITY, STEP), tmp_path / "ds.npz")
    img = write_folder(tmp_path / "img", pairs, first=2)  # frames 2..7 of 10
    out = tmp_path / "out.npz"
    assert main(["track", str(ds_path), str(img), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert "000000.png: no such image" in err and "--frames" in err
    assert main(["track", str(ds_path), str(img), "-o", str(out), "-q", "--frames", "2:8"]) == 0
    ds, ds_in = load_dataset(out), load_dataset(ds_path)
    assert ds.n_frames == N and np.array_equal(ds.timestamps_s, ds_in.timestamps_s[2:8])
    assert "output frame 0 is input frame 2" in capsys.readouterr().out


def one_line_error(capsys, args: list[str], needle: str) -> str:
    assert main(args) == 2
    captured = capsys.readouterr()
    lines = [x for x in captured.err.splitlines() if x.strip() and not x.startswith("track [")]
    assert len(lines) == 1, captured.err
    assert needle in lines[0], lines[0]
    assert "Traceback" not in captured.err
    return lines[0]


@pytest.mark.parametrize("damage", ["missing", "unreadable", "wrong_size", "truncated"])
def test_bad_image_is_one_line_exit_2_and_no_output(tmp_path, pairs, capsys, damage):
    ds_path, img = make_case(tmp_path, pairs)
    victim = img / "right" / "000004.png"
    if damage == "missing":
        victim.unlink()
    elif damage == "unreadable":
        victim.write_bytes(b"not a png at all")
    elif damage == "truncated":
        victim.write_bytes(victim.read_bytes()[:200])
    else:
        cv2.imwrite(str(victim), np.zeros((SHAPE[0], SHAPE[1] - 8), np.uint8))
    out = tmp_path / "out.npz"
    line = one_line_error(capsys, ["track", str(ds_path), str(img), "-o", str(out)], str(victim))
    assert {"missing": "no such image", "unreadable": "not a readable image", "truncated": "not a readable image",
            "wrong_size": "size 312 x 240 px, expected 320 x 240"}[damage] in line
    assert leftovers(tmp_path) == []


def test_image_size_that_does_not_fit_K_is_refused(tmp_path, capsys):
    small = stereo_sequence((100, 120), seed=3, disparity_px=DISPARITY, step_px=(STEP, 0.0), n_frames=N)
    ds_path, img = make_case(tmp_path, small)  # K's principal point (159.5, 119.5) is outside 120 x 100
    one_line_error(capsys, ["track", str(ds_path), str(img), "-o", str(tmp_path / "out.npz")],
                   "lies outside it")
    assert leftovers(tmp_path) == []


@pytest.mark.slow
def test_off_centre_principal_point_is_a_warning(tmp_path, capsys):
    wide = stereo_sequence((240, 640), seed=3, disparity_px=DISPARITY, step_px=(STEP, 0.0), n_frames=N)
    ds_path, img = make_case(tmp_path, wide)  # cx = 159.5 in a 640 px wide image
    assert main(["track", str(ds_path), str(img), "-o", str(tmp_path / "out.npz"), "-q"]) == 0
    assert "far from the image centre" in capsys.readouterr().err


@pytest.mark.parametrize("case", ["directory", "suffix", "input", "no_folder", "not_required"])
def test_bad_output_is_refused_before_the_work(tmp_path, pairs, capsys, case):
    ds_path, img = make_case(tmp_path, pairs)
    (img / "left" / "000000.png").unlink()  # the work would fail: the -o check must come first
    out = {"directory": tmp_path, "suffix": tmp_path / "out.txt", "input": ds_path,
           "no_folder": tmp_path / "nowhere" / "out.npz", "not_required": None}[case]
    needle = {"directory": "is a directory", "suffix": "name it *.npz", "input": "is the input dataset",
              "no_folder": "does not exist", "not_required": "-o OUT.npz is required"}[case]
    args = ["track", str(ds_path), str(img)] + ([] if out is None else ["-o", str(out)])
    one_line_error(capsys, args, needle)
    assert load_dataset(ds_path).n_frames == N  # the input is untouched


def test_bad_folder_and_dataset_are_one_line(tmp_path, pairs, capsys):
    ds_path, img = make_case(tmp_path, pairs)
    out = str(tmp_path / "out.npz")
    one_line_error(capsys, ["track", str(ds_path), str(tmp_path / "nope"), "-o", out], "no such image folder")
    (tmp_path / "empty").mkdir()
    one_line_error(capsys, ["track", str(ds_path), str(tmp_path / "empty"), "-o", out], "no stereo image folders")
    one_line_error(capsys, ["track", str(tmp_path / "missing.npz"), str(img), "-o", out], "no such file")
    one_line_error(capsys, ["track", str(ds_path), str(img), "-o", out, "--frames", "3:99"], "not within")


def test_bench_prints_medians_with_and_without_io(tmp_path, pairs, capsys):
    ds_path, img = make_case(tmp_path, pairs)
    assert main(["track", str(ds_path), str(img), "--bench", "-q"]) == 0
    text = capsys.readouterr().out
    assert "front end, images in memory   median" in text and "with I/O (wall clock)" in text
    assert "load average" in text and "cv2.setNumThreads(1)" in text
    assert not (tmp_path / "out.npz").exists()


def test_manifest_must_match_the_dataset(tmp_path, pairs, capsys):
    ds_path, img = make_case(tmp_path, pairs)
    K = load_dataset(ds_path).camera.K
    manifest = {"format": "simgen-render/1", "width_px": SHAPE[1], "height_px": SHAPE[0], "K": K.tolist(),
                "baseline_m": 0.5, "n_frames": N, "frames": [1, N]}
    write_folder(img, [], manifest=manifest)
    out = tmp_path / "out.npz"
    assert main(["track", str(ds_path), str(img), "-o", str(out), "-q"]) == 0
    assert load_dataset(out).n_frames == N - 1  # the manifest's range
    manifest["K"][0][0] += 10.0
    write_folder(img, [], manifest=manifest)
    one_line_error(capsys, ["track", str(ds_path), str(img), "-o", str(out)], "differs from the dataset's K")
    os.unlink(img / "render.json")


def test_missing_depth_map_is_one_line_before_the_work(tmp_path, pairs, capsys):
    ds_path, img = make_case(tmp_path, pairs, truth=True, depth=True)
    victim = img / "depth" / "000003.npz"
    victim.unlink()
    one_line_error(capsys, ["track", str(ds_path), str(img), "-o", str(tmp_path / "out.npz")],
                   f"{victim}: no such depth map")
    assert leftovers(tmp_path) == []
