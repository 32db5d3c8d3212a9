"""Course npz I/O: validation errors name file and key, exact round trips, real files."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from visslam.core import se3
from visslam.errors import DatasetError
from visslam.io.dataset import Dataset, GroundTruth, NoiseParams
from visslam.io.npz import load_dataset, save_dataset
from visslam.io.summary import summarize

N, M = 6, 5
REAL_KEYS_B = {"time_stamps", "features", "linear_velocity", "angular_velocity", "K", "b", "imu_T_cam"}
REAL_KEYS_A = {"time_stamps", "features", "linear_velocity", "rotational_velocity", "K", "b", "cam_T_imu"}


def valid_arrays(fmt: str = "B") -> dict[str, np.ndarray]:
    """A tiny dataset with the real files' keys, shapes and dtypes."""
    rng = np.random.default_rng(3)
    features = np.full((4, M, N), -1.0)
    for j in range(M):  # one contiguous run per landmark
        k0 = j % 3
        features[:, j, k0:k0 + 3] = rng.uniform(100, 600, size=(4, 3))
    ext = se3.exp(np.array([1.5, 0.0, -0.6, 0.1, -0.2, 0.3]))
    arrays = {
        "time_stamps": (1.3e9 + 0.1 * np.arange(N))[None, :],
        "features": features,
        "linear_velocity": rng.normal(size=(3, N)),
        "K": np.array([[552.5, 0.0, 682.0], [0.0, 552.5, 238.8], [0.0, 0.0, 1.0]]),
        "b": np.array(0.6),
    }
    if fmt == "B":
        arrays.update(angular_velocity=rng.normal(size=(3, N)), imu_T_cam=ext)
    else:
        arrays.update(rotational_velocity=rng.normal(size=(3, N)), cam_T_imu=ext)
    return arrays


def write(path: Path, arrays: dict) -> Path:
    np.savez_compressed(path, **arrays)
    return path


def with_change(key: str, value) -> dict:
    a = valid_arrays()
    if value is None:
        del a[key]
    else:
        a[key] = value
    return a


def features_with(entry: tuple, value: float) -> np.ndarray:
    f = valid_arrays()["features"].copy()
    f[entry] = value
    return f


BAD_CASES = {
    "missing time_stamps": ("time_stamps", with_change("time_stamps", None), "missing"),
    "missing features": ("features", with_change("features", None), "missing"),
    "missing angular_velocity": ("angular_velocity", with_change("angular_velocity", None), "missing"),
    "no extrinsic": ("imu_T_cam", with_change("imu_T_cam", None), "missing"),
    "features wrong N": ("features", with_change("features", np.full((4, M, N + 1), -1.0)), "shape"),
    "features wrong rows": ("features", with_change("features", np.full((3, M, N), -1.0)), "shape"),
    "velocity wrong shape": ("linear_velocity", with_change("linear_velocity", np.zeros((N, 3))), "shape"),
    "K wrong shape": ("K", with_change("K", np.eye(4)), "shape"),
    "features float32": ("features", with_change("features", valid_arrays()["features"].astype(np.float32)), "dtype"),
    "timestamps int": ("time_stamps", with_change("time_stamps", np.arange(N)[None, :]), "dtype"),
    "NaN velocity": ("linear_velocity", with_change("linear_velocity", np.full((3, N), np.nan)), "non-finite"),
    "Inf feature": ("features", with_change("features", features_with((0, 0, 5), np.inf)), "non-finite"),
    "partial -1": ("features", with_change("features", features_with((2, 0, 0), -1.0)), "all four"),
    "time not increasing": ("time_stamps", with_change("time_stamps", np.array([[0.0, 0.1, 0.1, 0.3, 0.4, 0.5]])),
                            "strictly increasing"),
    "K last row": ("K", with_change("K", np.array([[500.0, 0, 300], [0, 500, 200], [0, 0, 2.0]])), "intrinsic"),
    "K negative focal": ("K", with_change("K", np.array([[-500.0, 0, 300], [0, 500, 200], [0, 0, 1.0]])), "focal"),
    "K skew": ("K", with_change("K", np.array([[500.0, 3, 300], [0, 500, 200], [0, 0, 1.0]])), "skew"),
    "b zero": ("b", with_change("b", np.array(0.0)), "> 0"),
    "b negative": ("b", with_change("b", np.array(-0.5)), "> 0"),
    "extrinsic scaled": ("imu_T_cam", with_change("imu_T_cam", np.diag([2.0, 1, 1, 1])), "rigid"),
    "extrinsic reflection": ("imu_T_cam", with_change("imu_T_cam", np.diag([-1.0, 1, 1, 1])), "rigid"),
    "extrinsic last row": ("imu_T_cam", with_change("imu_T_cam", np.array(
        [[1.0, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]])), "rigid"),
    "object array": ("K", with_change("K", np.array([{"fx": 1}, None], dtype=object)), "allow_pickle"),
}


@pytest.mark.parametrize("case", sorted(BAD_CASES))
def test_malformed_file_gives_documented_error(tmp_path, case):
    key, arrays, phrase = BAD_CASES[case]
    path = write(tmp_path / "bad.npz", arrays)
    with pytest.raises(DatasetError) as info:
        load_dataset(path)
    message = str(info.value)
    assert str(path) in message and f"'{key}'" in message and phrase in message
    assert info.value.key == key


@pytest.mark.parametrize("content", [b"this is not an npz\n", b""])
def test_not_an_npz(tmp_path, content):
    path = tmp_path / "x.npz"
    path.write_bytes(content)
    with pytest.raises(DatasetError, match="not an npz"):
        load_dataset(path)


def test_plain_npy_is_not_an_npz(tmp_path):
    path = tmp_path / "x.npz"
    with open(path, "wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(DatasetError, match="not an npz"):
        load_dataset(path)


def test_missing_file(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path / "absent.npz")


def test_directory_is_not_a_file(tmp_path):
    with pytest.raises(DatasetError, match="is a directory"):
        load_dataset(tmp_path)


def test_valid_files_of_both_formats_load(tmp_path):
    for fmt in "AB":
        ds = load_dataset(write(tmp_path / f"ok{fmt}.npz", valid_arrays(fmt)))
        assert ds.format == fmt and ds.n_frames == N and ds.n_landmarks == M
        assert len(ds.observations) == 3 * M
        assert np.array_equal(ds.observations.to_dense(), valid_arrays(fmt)["features"])



def test_format_a_extrinsic_inverted(tmp_path):
    a = valid_arrays("A")
    ds = load_dataset(write(tmp_path / "a.npz", a))
    assert np.allclose(ds.camera.imu_T_cam @ a["cam_T_imu"], np.eye(4), atol=1e-12)


def test_dataset_is_immutable(tmp_path):
    ds = load_dataset(write(tmp_path / "ok.npz", valid_arrays()))
    with pytest.raises(ValueError):
        ds.linear_velocity_imu[0, 0] = 1.0
    with pytest.raises(ValueError):
        ds.observations.z_px[0, 0] = 1.0


def synthetic_dataset() -> Dataset:
    """A dataset with every optional part, built directly."""
    base = load_dataset_from(valid_arrays())
    rng = np.random.default_rng(11)
    T = se3.exp(rng.normal(size=(N, 6)))
    obs = base.observations
    gt = GroundTruth(
        world_T_imu=T, m_world=rng.normal(size=(M, 3)),
        linear_velocity_imu=rng.normal(size=(N, 3)), angular_velocity_imu=rng.normal(size=(N, 3)),
        outlier=rng.random(len(obs)) < 0.3,
        bias_linear_velocity=rng.normal(size=(N, 3)), bias_angular_velocity=None,
    )
    noise = NoiseParams(np.array([0.1, 0.1, 0.1]), np.array([0.01, 0.01, 0.02]), np.array([1.0, 1.0, 1.0, 1.5]), 0.05)
    from dataclasses import replace
    return replace(base, ground_truth=gt, noise=noise, scenario_toml="seed = 5\n[trajectory]\nkind = 'loop'\n",
                   seed=5, path=None)




def load_dataset_from(arrays: dict) -> Dataset:
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        return load_dataset(write(Path(d) / "x.npz", arrays))


@pytest.mark.parametrize("fmt", ["A", "B"])
def test_save_load_round_trip_is_exact(tmp_path, fmt):
    ds = synthetic_dataset()
    out = save_dataset(ds, tmp_path / "rt.npz", format=fmt)
    back = load_dataset(out)
    assert back.format == fmt
    for name in ("timestamps_s", "linear_velocity_imu", "angular_velocity_imu"):
        assert np.array_equal(getattr(back, name), getattr(ds, name))
    assert np.array_equal(back.camera.K, ds.camera.K) and back.camera.baseline_m == ds.camera.baseline_m
    # format A stores the inverse: exact up to the round-off of inverting twice
    assert np.allclose(back.camera.imu_T_cam, ds.camera.imu_T_cam, rtol=0, atol=1e-15)
    for name in ("frame", "landmark", "z_px", "frame_start"):
        assert np.array_equal(getattr(back.observations, name), getattr(ds.observations, name))
    g0, g1 = ds.ground_truth, back.ground_truth
    for name in ("world_T_imu", "m_world", "linear_velocity_imu", "angular_velocity_imu", "outlier",
                 "bias_linear_velocity"):
        assert np.array_equal(getattr(g1, name), getattr(g0, name))
    assert g1.bias_angular_velocity is None
    for name in ("sigma_linear_velocity", "sigma_angular_velocity", "sigma_pixel"):
        assert np.array_equal(getattr(back.noise, name), getattr(ds.noise, name))
    assert back.noise.outlier_fraction == ds.noise.outlier_fraction
    assert back.scenario_toml == ds.scenario_toml and back.seed == ds.seed


@pytest.mark.parametrize("fmt", ["A", "B"])
def test_written_file_loads_in_code_for_real_files(tmp_path, fmt):
    """Plain np.load sees the real files' keys, shapes, dtypes and the -1 convention."""
    ds = synthetic_dataset()
    path = save_dataset(ds, tmp_path / "w.npz", format=fmt)
    with np.load(path, allow_pickle=False) as z:
        keys = set(z.files)
        course = REAL_KEYS_B if fmt == "B" else REAL_KEYS_A
        assert course <= keys
        assert all(k.startswith(("gt_", "noise_")) or k in ("scenario_toml", "seed") for k in keys - course)
        assert z["time_stamps"].shape == (1, N) and z["features"].shape == (4, M, N)
        assert z["b"].shape == () and z["K"].shape == (3, 3)
        for k in course:
            assert z[k].dtype == np.float64
        f = z["features"]
        unobserved = np.all(f == -1, axis=0)
        assert unobserved.sum() == M * N - len(ds.observations)
        assert np.array_equal(f, ds.observations.to_dense())
        assert z["gt_world_T_imu"].shape == (4, 4, N) and z["gt_outlier"].dtype == np.bool_


def test_save_is_atomic_and_keeps_old_file_on_failure(tmp_path, monkeypatch):
    ds = synthetic_dataset()
    path = save_dataset(ds, tmp_path / "keep.npz")
    before = path.read_bytes()
    import visslam.io.npz as npz

    def explode(fh, obs):
        fh.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(npz, "_write_features", explode)
    with pytest.raises(RuntimeError):
        save_dataset(ds, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.npz"]


@pytest.mark.slow
def test_cli_info_bad_file_is_one_line_exit_2(tmp_path):
    path = write(tmp_path / "bad.npz", with_change("b", np.array(-1.0)))
    proc = subprocess.run([sys.executable, "-m", "visslam.cli.main", "info", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "'b'" in lines[0] and str(path) in lines[0]
    assert "Traceback" not in proc.stderr


# ----------------------------------------------------------------- real files

REAL_EXPECTED = {  # from FORMAT.md: N, M, observations per frame (mean, min, max)
    "03.npz": ("B", 1010, 5105, 65.7, 17, 129),
    "0027.npz": ("A", 1106, 3950, None, None, None),
}


@pytest.mark.parametrize("name", sorted(REAL_EXPECTED))
def test_real_file_loads(real_data_dir, name):
    fmt, n, m, mean, lo, hi = REAL_EXPECTED[name]
    ds = load_dataset(real_data_dir / name)
    assert (ds.format, ds.n_frames, ds.n_landmarks) == (fmt, n, m)
    assert se3.is_rigid(ds.camera.imu_T_cam)
    s = summarize(ds)
    if mean is not None:
        assert round(s.obs_per_frame[0], 1) == mean and s.obs_per_frame[1:] == (lo, hi)
        assert round(s.disparity_px[0], 2) == 6.65
        assert (s.track_length[1], s.track_length[2]) == (8, 129)


@pytest.mark.slow
def test_real_file_sparse_equals_dense(real_data_dir):
    path = real_data_dir / "03.npz"
    ds = load_dataset(path)
    with np.load(path) as z:
        assert np.array_equal(ds.observations.to_dense(), z["features"])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["03.npz", "0027.npz"])
def test_cli_info_on_real_files(real_data_dir, name):
    proc = subprocess.run([sys.executable, "-m", "visslam.cli.main", "info", str(real_data_dir / name)],
                          capture_output=True, text=True, check=True)
    out = proc.stdout
    fmt, n, m, mean, lo, hi = REAL_EXPECTED[name]
    assert f"frames N        {n}" in out and f"landmarks M     {m}" in out
    assert f"format          {fmt}" in out and "ground truth    no" in out
    if mean is not None:
        assert f"obs per frame   mean {mean}, min {lo}, max {hi}" in out


def test_saved_file_has_normal_permissions(tmp_path):
    """Atomic writes go through mkstemp (mode 0600); the result must be a normal file."""
    import os

    mask = os.umask(0o022)
    try:
        path = save_dataset(synthetic_dataset(), tmp_path / "perm.npz")
    finally:
        os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o644


@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_the_same_dataset_gives_the_same_bytes_whenever_it_is_written(tmp_path, monkeypatch, layout):
    """No wall-clock time in the zip members: a file written years later is byte-identical."""
    import time

    ds = synthetic_dataset()
    real_time = time.time
    paths = []
    for i, offset in enumerate((0.0, 3.2e8)):  # now, and about ten years on
        monkeypatch.setattr(time, "time", lambda offset=offset: real_time() + offset)
        paths.append(save_dataset(ds, tmp_path / f"{i}.npz", layout=layout))
    assert paths[0].read_bytes() == paths[1].read_bytes()
    assert load_dataset(paths[1]).observations.z_px.shape == ds.observations.z_px.shape
