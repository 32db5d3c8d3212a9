"""Both real course files run in every mode (skipped when ../shared/data/real is absent)."""

from __future__ import annotations

import numpy as np
import pytest

from visslam.filter.config import FilterConfig
from visslam.filter.noise import NoiseConfig
from visslam.filter.run import run_filter
from visslam.io.npz import load_dataset

pytestmark = pytest.mark.slow  # the real course files through the filter in every mode

_cache: dict[str, object] = {}


def dataset(real_data_dir, name):
    if name not in _cache:
        _cache[name] = load_dataset(real_data_dir / name)
    return _cache[name]


def check_result(r, ds):
    assert r.world_T_imu.shape == (ds.n_frames, 4, 4) and np.all(np.isfinite(r.world_T_imu))
    assert np.all(np.isfinite(r.pose_covariance))
    ok = r.landmark_initialized
    assert np.all(np.isfinite(r.m_world[ok])) and np.all(np.isfinite(r.landmark_covariance[ok]))
    if r.mode != "predict":
        assert ok.sum() > 0.95 * ds.n_landmarks  # every feature used, none subsampled
        total = r.n_updates + r.n_rejected + r.n_skipped + r.n_initialized
        assert np.array_equal(total, ds.observations.per_frame_counts())


@pytest.mark.parametrize("name", ["03.npz", "0027.npz"])
@pytest.mark.parametrize("mode", ["predict", "mapping", "slam"])
def test_real_file_every_mode(real_data_dir, name, mode):
    ds = dataset(real_data_dir, name)
    r = run_filter(ds, mode, FilterConfig(fix_extrinsic="auto"))
    check_result(r, ds)
    expected = ["rotation flipped", "translation unchanged"] if name == "03.npz" else \
        ["rotation unchanged", "translation inverted"]  # the doctor's verdicts (docs/doctor.md)
    assert all(e in r.info["fix_extrinsic"] for e in expected), r.info["fix_extrinsic"]
    if mode == "slam":
        _cache[f"slam-{name}"] = r
        # the pose covariance is a proper covariance at every frame
        assert np.all(np.linalg.eigvalsh(r.pose_covariance) > 0)


def test_flipped_extrinsic_makes_vision_agree_with_the_imu(real_data_dir):
    """On 03.npz the doctor's fix turns most gate rejections into updates. With the course's
    landmark rule (``immediate``): the default two-view counts a landmark whose first update
    fails as a new initialization, which hides the rejections this test counts."""
    ds = dataset(real_data_dir, "03.npz")
    fixed = run_filter(ds, "slam", FilterConfig(fix_extrinsic="flip", landmark_init="immediate"))
    raw = run_filter(ds, "slam", FilterConfig(fix_extrinsic="none", landmark_init="immediate"))
    assert rejection_rate(fixed) < 0.5 * rejection_rate(raw)


def rejection_rate(r) -> float:
    """Share of the gated observations that failed the gate (rejected, or split their track)."""
    failed = r.n_rejected.sum() + (0 if r.n_split is None else r.n_split.sum())
    return float(failed / (r.n_updates.sum() + failed))


# The gate is for outliers: with sensible defaults it rejects a minority of a real file's
# observations (with sigma_w = 0.02 rad/s it rejected 27 % of 0027.npz's).
MAX_DEFAULT_REJECTION = 0.15


@pytest.mark.parametrize("name", ["03.npz", "0027.npz"])
def test_default_noise_is_sensible_on_real_files(real_data_dir, name):
    ds = dataset(real_data_dir, name)
    r = _cache.get(f"slam-{name}") or run_filter(ds, "slam", FilterConfig(fix_extrinsic="auto"))
    assert rejection_rate(r) < MAX_DEFAULT_REJECTION
    assert 1.0 < float(np.mean(r.nis)) < 4.5  # neither far too cautious nor overconfident


def test_companion_a_too_small_gyro_sigma_fails_the_default_check(real_data_dir):
    ds = dataset(real_data_dir, "0027.npz")
    r = run_filter(ds, "slam", FilterConfig(noise=NoiseConfig(sigma_angular_velocity=0.02)))
    assert not rejection_rate(r) < MAX_DEFAULT_REJECTION
