"""The sparse observation layout: what simgen writes for long sequences and visslam reads."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.errors import DatasetError
from visslam.io.npz import load_dataset, save_dataset

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def dataset():
    s = override(load_scenario(ROOT / "scenarios/urban_canyon.toml"), trajectory__n_frames=80,
                 camera__outlier_fraction=0.1)
    return generate(s)


def same(a, b) -> None:
    oa, ob = a.observations, b.observations
    for x, y in [(oa.frame, ob.frame), (oa.landmark, ob.landmark), (oa.z_px, ob.z_px),
                 (a.ground_truth.outlier, b.ground_truth.outlier), (a.ground_truth.m_world, b.ground_truth.m_world),
                 (a.timestamps_s, b.timestamps_s), (a.twists_imu, b.twists_imu)]:
        assert np.array_equal(x, y)
    assert (oa.n_frames, oa.n_landmarks) == (ob.n_frames, ob.n_landmarks)


def test_sparse_and_dense_files_load_to_the_same_dataset(dataset, tmp_path):
    dense = load_dataset(save_dataset(dataset, tmp_path / "d.npz"))
    sparse = load_dataset(save_dataset(dataset, tmp_path / "s.npz", layout="sparse"))
    same(dense, dataset)
    same(sparse, dataset)
    assert dataset.ground_truth.outlier.any()
    with zipfile.ZipFile(tmp_path / "s.npz") as zf:
        names = set(zf.namelist())
    assert {"obs_frame.npy", "obs_column.npy", "obs_z.npy", "n_columns.npy", "gt_obs_outlier.npy"} <= names
    assert "features.npy" not in names and "gt_outlier.npy" not in names


def test_sparse_pixels_member_holds_only_the_observations(dataset, tmp_path):
    # 4 float64 per observation (plus the npy header), not 4 * M * N as in features
    with zipfile.ZipFile(save_dataset(dataset, tmp_path / "s.npz", layout="sparse")) as zf:
        raw = zf.getinfo("obs_z.npy").file_size
    assert raw < 4 * 8 * len(dataset.observations) + 256


def rewrite(src: Path, dst: Path, **replace: np.ndarray) -> Path:
    with np.load(src, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays.update(replace)
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize(
    "change, key, needle",
    [
        (lambda a: {"obs_frame": a["obs_frame"] + a["time_stamps"].shape[1]}, "obs_frame", "outside [0,"),
        (lambda a: {"obs_column": a["obs_column"] - 1}, "obs_column", "outside [0,"),
        (lambda a: {"obs_column": a["obs_column"][::-1].copy(), "obs_frame": a["obs_frame"][::-1].copy()},
         "obs_column", "not sorted"),
        (lambda a: {"obs_z": a["obs_z"][:, :-1]}, "obs_z", "shape"),
        (lambda a: {"obs_frame": a["obs_frame"].astype(np.float64)}, "obs_frame", "expected an integer"),
        (lambda a: {"n_columns": np.array(-1)}, "n_columns", ">= 0"),
        (lambda a: {"gt_obs_outlier": a["gt_obs_outlier"][:-1]}, "gt_obs_outlier", "shape"),
    ],
)
def test_a_bad_sparse_file_is_one_error_naming_the_key(dataset, tmp_path, change, key, needle):
    good = save_dataset(dataset, tmp_path / "s.npz", layout="sparse")
    with np.load(good, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    bad = rewrite(good, tmp_path / "bad.npz", **change(arrays))
    with pytest.raises(DatasetError) as e:
        load_dataset(bad)
    assert f"key '{key}'" in str(e.value) and needle in str(e.value) and "\n" not in str(e.value)


def test_a_repeated_pair_is_refused(dataset, tmp_path):
    good = save_dataset(dataset, tmp_path / "s.npz", layout="sparse")
    with np.load(good, allow_pickle=False) as f:
        a = {k: f[k] for k in f.files}
    col = a["obs_column"].copy()
    col[1] = col[0]
    frame = a["obs_frame"].copy()
    frame[1] = frame[0]
    with pytest.raises(DatasetError, match="repeated"):
        load_dataset(rewrite(good, tmp_path / "bad.npz", obs_column=col, obs_frame=frame))


def test_dense_outlier_flags_are_read_in_row_blocks(dataset, tmp_path, monkeypatch):
    import visslam.io.npz as npz

    path = save_dataset(dataset, tmp_path / "d.npz")
    monkeypatch.setattr(npz, "_BLOCK_BYTES", 7 * dataset.n_frames)  # 7 rows per block
    assert np.array_equal(load_dataset(path).ground_truth.outlier, dataset.ground_truth.outlier)
    # and the file does not change with the block size it is written in
    assert save_dataset(dataset, tmp_path / "d2.npz").read_bytes() == path.read_bytes()
