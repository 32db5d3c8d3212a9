"""Noiseless synthetic data: every mode recovers the truth; noise and config handling."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.errors import ConfigError
from visslam.filter.config import FilterConfig, load_config
from visslam.filter.noise import NoiseConfig, from_dataset
from visslam.filter.run import run_filter

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"


@pytest.fixture(scope="module")
def noiseless():
    sc = override(load_scenario(SCENARIO), trajectory__n_frames=150, camera__noise_sigma_px=0.0,
                  camera__outlier_fraction=0.0, imu__noise_sigma_v=[0.0] * 3, imu__noise_sigma_w=[0.0] * 3)
    return generate(sc, seed=7)


@pytest.mark.parametrize("mode,poses", [("predict", "deadreckoning"), ("mapping", "deadreckoning"),
                                        ("mapping", "truth"), ("slam", "deadreckoning")])
def test_every_mode_recovers_the_truth(noiseless, mode, poses):
    gt = noiseless.ground_truth
    r = run_filter(noiseless, mode, FilterConfig(noise=from_dataset(noiseless), poses=poses))
    pos_err = np.linalg.norm(r.positions_xyz - gt.world_T_imu[:, :3, 3], axis=1)
    rot_err = np.linalg.norm(r.world_T_imu[:, :3, :3] - gt.world_T_imu[:, :3, :3], axis=(1, 2))
    assert pos_err.max() < 1e-6 and rot_err.max() < 1e-8
    if mode == "predict":
        assert not r.landmark_initialized.any()
        return
    ok = r.landmark_initialized
    # SLAM's default (landmark_init two-view) maps a column once a second observation confirms it
    seen = noiseless.observations.track_lengths() >= (2 if mode == "slam" else 1)
    assert ok.sum() > 0.9 * np.count_nonzero(seen)
    assert np.linalg.norm(r.m_world[ok] - gt.m_world[ok], axis=1).max() < 1e-6
    assert r.n_rejected.sum() == 0 and r.n_updates.sum() > 0


def test_slam_with_inflated_noise_still_recovers(noiseless):
    """With a filter that assumes noise that is not there, a noiseless run still lands on the truth."""
    gt = noiseless.ground_truth
    noise = NoiseConfig(sigma_linear_velocity=0.1, sigma_angular_velocity=0.01, sigma_pixel=0.5)
    r = run_filter(noiseless, "slam", FilterConfig(noise=noise))
    assert np.abs(r.positions_xyz - gt.world_T_imu[:, :3, 3]).max() < 1e-6


@pytest.mark.parametrize("landmark_init", ["two-view", "immediate", "delayed"])
def test_counts_add_up(noiseless, landmark_init):
    r = run_filter(noiseless, "slam", FilterConfig(noise=from_dataset(noiseless), landmark_init=landmark_init))
    total = r.n_updates + r.n_rejected + r.n_skipped + r.n_initialized
    assert np.array_equal(total, noiseless.observations.per_frame_counts())
    if landmark_init == "immediate":
        assert r.n_initialized.sum() == r.landmark_initialized.sum()
    else:  # noiseless: every column seen twice is confirmed by its second view, no single view is mapped
        lengths = noiseless.observations.track_lengths()
        assert np.array_equal(r.landmark_initialized, lengths >= 2)
        initialized = lengths >= (1 if landmark_init == "two-view" else 2)  # delayed: from the second view
        assert r.n_initialized.sum() == np.count_nonzero(initialized)


def test_process_noise_matches_generator_convention():
    n = NoiseConfig(sigma_linear_velocity=[0.1, 0.2, 0.3], sigma_angular_velocity=0.01, sigma_pixel=[1, 2, 3, 4])
    W = n.process_noise(0.5)
    assert np.allclose(np.diag(W), (0.5 * np.array([0.1, 0.2, 0.3, 0.01, 0.01, 0.01])) ** 2)
    assert np.count_nonzero(W - np.diag(np.diag(W))) == 0
    assert np.allclose(np.diag(n.pixel_noise()), [1, 4, 9, 16])


def test_noise_from_dataset_or_defaults(noiseless):
    assert from_dataset(noiseless).source == "dataset"
    assert min(from_dataset(noiseless).sigma_pixel) > 0  # V stays PD for a noiseless file
    bare = dataclasses.replace(noiseless, noise=None)
    assert from_dataset(bare) == NoiseConfig()


def test_toml_and_overrides(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[noise]\nsigma_pixel = 2.0\nsigma_linear_velocity = [0.1, 0.2, 0.3]\n"
                 "[filter]\ngate_probability = 0.99\nmin_disparity_px = 2.5\n")
    cfg = load_config(f, FilterConfig())
    assert cfg.noise.sigma_pixel == (2.0,) * 4 and cfg.noise.sigma_linear_velocity == (0.1, 0.2, 0.3)
    assert cfg.gate_probability == 0.99 and cfg.min_disparity_px == 2.5
    assert cfg.noise.with_overrides({"sigma_pixel": 3.0}, "cli").sigma_pixel == (3.0,) * 4


@pytest.mark.parametrize("text,needle", [
    ("[noise]\nsigma_pixel = 0\n", "sigma_pixel"),
    ("[noise]\nsigma_v = 1\n", "sigma_v"),
    ("[noise]\nsigma_pixel = [1, 2]\n", "sigma_pixel"),
    ("[filter]\ngate_probability = 2\n", "gate_probability"),
    ("[filter]\nbogus = 1\n", "bogus"),
    ("[other]\n", "other"),
    ("not toml = = 1", "TOML"),
])
def test_bad_config_names_the_field(tmp_path, text, needle):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        load_config(f, FilterConfig())
