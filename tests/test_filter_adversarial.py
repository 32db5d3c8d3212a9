"""Adversarial observations leave every mode's estimate finite and are counted."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.filter.config import FilterConfig
from visslam.filter.noise import from_dataset
from visslam.filter.run import run_filter
from visslam.io.dataset import Observations, frozen_array

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def clean():
    return generate(override(load_scenario(SCENARIO), trajectory__n_frames=80), seed=5)


def with_observations(ds, z):
    o = ds.observations
    return replace(ds, observations=Observations.from_arrays(o.frame, o.landmark, z, o.n_frames, o.n_landmarks))


def corrupt(ds, rng):
    """Zero and negative disparities, NaN rows and huge innovations on random observations."""
    z = np.array(ds.observations.z_px)
    rows = rng.permutation(z.shape[0])[: 4 * (z.shape[0] // 20)].reshape(4, -1)
    z[rows[0], 2] = z[rows[0], 0]  # zero disparity
    z[rows[1], 2] = z[rows[1], 0] + 7.0  # negative disparity
    z[rows[2]] = np.nan  # unusable row
    z[rows[3], :2] += 5e4  # huge innovation, same disparity (a plausible-looking depth)
    z[rows[3], 2:] += 5e4
    return with_observations(ds, z)


def long_gap(ds, frame: int, gap_s: float):
    t = np.array(ds.timestamps_s)
    t[frame:] += gap_s
    return replace(ds, timestamps_s=frozen_array(t))


def assert_finite(r):
    assert np.all(np.isfinite(r.world_T_imu)) and np.all(np.isfinite(r.pose_covariance))
    ok = r.landmark_initialized
    assert np.all(np.isfinite(r.m_world[ok])) and np.all(np.isfinite(r.landmark_covariance[ok]))
    assert np.all(np.isnan(r.m_world[~ok]))
    assert np.all(np.isfinite(r.nis))


@pytest.mark.parametrize("mode", ["predict", "mapping", "slam"])
def test_corrupted_observations(clean, mode):
    ds = corrupt(clean, np.random.default_rng(0))
    r = run_filter(ds, mode, FilterConfig(noise=from_dataset(clean)))
    assert_finite(r)
    if mode != "predict":
        assert r.n_skipped.sum() >= len(ds.observations) // 10  # zero/negative disparity and NaN rows
        assert r.n_rejected.sum() > 0  # huge innovations gated
        total = r.n_updates + r.n_rejected + r.n_skipped + r.n_initialized
        assert np.array_equal(total, ds.observations.per_frame_counts())


@pytest.mark.parametrize("mode", ["predict", "mapping", "slam"])
def test_long_time_gap_puts_points_behind_the_camera(clean, mode):
    """A 1000 s gap: the prediction carries the rig kilometres on, every landmark ends up
    behind the camera (skipped), the covariance explodes, yet everything stays finite."""
    ds = long_gap(clean, 40, 1000.0)
    r = run_filter(ds, mode, FilterConfig(noise=from_dataset(clean)))
    assert_finite(r)
    if mode != "predict":
        assert r.n_skipped[40] > 0
    if mode in ("predict", "slam"):
        assert np.trace(r.pose_covariance[40]) > 1e3 * np.trace(r.pose_covariance[39])


def test_everything_at_once(clean):
    ds = long_gap(corrupt(clean, np.random.default_rng(1)), 30, 500.0)
    r = run_filter(ds, "slam", FilterConfig(noise=from_dataset(clean), gate_probability=0.9))
    assert_finite(r)
    assert np.all(np.linalg.eigvalsh(r.pose_covariance) > 0)
