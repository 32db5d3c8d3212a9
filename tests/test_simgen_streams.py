"""Determinism and independence of simgen's random streams."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.io.npz import save_dataset

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
LOOP = override(
    load_scenario(SCENARIOS / "loop_small.toml"),
    trajectory__n_frames=150,
    camera__outlier_fraction=0.05,
    trajectory__timestamp_jitter_s=0.001,
)


def same_structure(a, b) -> bool:
    return np.array_equal(a.observations.frame, b.observations.frame) and np.array_equal(
        a.observations.landmark, b.observations.landmark
    )


def test_same_scenario_and_seed_give_identical_files(tmp_path):
    p1 = save_dataset(generate(LOOP, 4), tmp_path / "a.npz")
    p2 = save_dataset(generate(LOOP, 4), tmp_path / "b.npz")
    p3 = save_dataset(generate(LOOP, 5), tmp_path / "c.npz")
    assert p1.read_bytes() == p2.read_bytes()
    assert p1.read_bytes() != p3.read_bytes()


def test_seed_none_uses_the_scenario_seed():
    a, b = generate(LOOP), generate(LOOP, LOOP.seed)
    assert a.seed == LOOP.seed and np.array_equal(a.observations.z_px, b.observations.z_px)


def test_pixel_noise_changes_leave_world_motion_and_tracks_alone():
    a = generate(LOOP, 3)
    b = generate(override(LOOP, camera__noise_sigma_px=2.5), 3)
    assert same_structure(a, b)
    for x, y in [
        (a.ground_truth.world_T_imu, b.ground_truth.world_T_imu),
        (a.ground_truth.m_world, b.ground_truth.m_world),
        (a.twists_imu, b.twists_imu),
        (a.timestamps_s, b.timestamps_s),
        (a.ground_truth.outlier, b.ground_truth.outlier),
    ]:
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.observations.z_px, b.observations.z_px)


def test_imu_noise_changes_leave_observations_alone():
    a = generate(LOOP, 3)
    b = generate(override(LOOP, imu__noise_sigma_w=0.02, imu__bias_walk_v=0.01), 3)
    np.testing.assert_array_equal(a.observations.z_px, b.observations.z_px)
    assert same_structure(a, b)
    assert not np.array_equal(a.twists_imu, b.twists_imu)


def test_outlier_fraction_changes_leave_inlier_noise_alone():
    a = generate(LOOP, 3)
    b = generate(override(LOOP, camera__outlier_fraction=0.2), 3)
    both = ~a.ground_truth.outlier & ~b.ground_truth.outlier
    np.testing.assert_array_equal(a.observations.z_px[both], b.observations.z_px[both])


def test_track_changes_leave_world_and_motion_alone():
    wa, wb = [], []
    a = generate(LOOP, 3, world_out=wa)
    b = generate(override(LOOP, tracks__dropout_probability=0.3), 3, world_out=wb)
    np.testing.assert_array_equal(wa[0].m_world, wb[0].m_world)
    np.testing.assert_array_equal(a.ground_truth.world_T_imu, b.ground_truth.world_T_imu)
    assert b.n_landmarks > a.n_landmarks  # more drop-outs, more re-detected columns


def test_map_seed_fixes_the_world_while_seed_redraws_noise():
    wa, wb, wc = [], [], []
    a = generate(LOOP, 1, map_seed=7, world_out=wa)
    b = generate(LOOP, 2, map_seed=7, world_out=wb)
    c = generate(LOOP, 7, world_out=wc)  # the world of seed 7 is the world of map_seed 7
    for w in (wb, wc):
        np.testing.assert_array_equal(wa[0].m_world, w[0].m_world)
    np.testing.assert_array_equal(a.ground_truth.world_T_imu, b.ground_truth.world_T_imu)
    np.testing.assert_array_equal(a.timestamps_s, c.timestamps_s)
    assert not np.array_equal(a.twists_imu, b.twists_imu)
    assert a.seed == 1 and b.seed == 2
