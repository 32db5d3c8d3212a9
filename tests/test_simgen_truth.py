"""Noiseless simgen data is exact: dead reckoning and reprojection reproduce the truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, noiseless, override
from visslam.core import se3
from visslam.core.stereo import observe
from visslam.io.npz import load_dataset, save_dataset

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"

# every trajectory kind, short, plus stops and jitter where they apply
KINDS = {
    "loop": {"trajectory__kind": "loop"},
    "figure8": {"trajectory__kind": "figure8", "trajectory__lobe_radius_m": 20.0},
    "drive": {
        "trajectory__kind": "drive",
        "trajectory__stop_probability": 1.0,
        "trajectory__mean_straight_s": 1.0,
        "trajectory__stop_duration_s": 2.0,
        "trajectory__timestamp_jitter_s": 0.002,
    },
    "drive_profile": {
        "trajectory__kind": "drive",
        "trajectory__profile": [[0, 5, 0], [5, 8, 0.3], [10, 0, 0], [14, 6, -0.2]],
    },
    "waypoints": {
        "trajectory__kind": "waypoints",
        "trajectory__waypoints_m": [[0, 0], [30, 5], [50, 30], [20, 50]],
    },
    "waypoints_closed": {
        "trajectory__kind": "waypoints",
        "trajectory__closed": True,
        "trajectory__waypoints_m": [[0, 0], [40, 0], [40, 30], [0, 30]],
    },
    "helix": {
        "trajectory__kind": "helix",
        "trajectory__start_time_s": 1.3e9,
        "landmarks__height_m": [-10.0, 10.0],
    },
}


def scenario(kind: str, n_frames: int = 150):
    base = load_scenario(SCENARIOS / "loop_small.toml")
    return noiseless(override(base, trajectory__n_frames=n_frames, **KINDS[kind]))


def dead_reckon(T0: np.ndarray, twists: np.ndarray, tau: np.ndarray) -> np.ndarray:
    T = [T0]
    for k in range(twists.shape[0] - 1):
        T.append(T[-1] @ se3.exp(tau[k] * twists[k]))  # T[k+1] = T[k] exp(tau_k u_k^)
    return np.stack(T)


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_noiseless_dead_reckoning_and_reprojection_are_exact(kind):
    d = generate(scenario(kind))
    gt = d.ground_truth
    assert len(d.observations) > 100
    T = dead_reckon(gt.world_T_imu[0], d.twists_imu, d.tau_s)
    assert np.max(np.abs(T - gt.world_T_imu)) < 1e-9
    np.testing.assert_array_equal(d.linear_velocity_imu, gt.linear_velocity_imu)
    o = d.observations
    z = observe(d.camera, gt.world_T_imu[o.frame], gt.m_world[o.landmark])
    assert np.max(np.abs(z - o.z_px)) < 1e-9
    # rectified rig: vR equals vL exactly without noise
    np.testing.assert_allclose(o.z_px[:, 3], o.z_px[:, 1], atol=1e-9)


def test_motion_kinds_have_the_expected_degrees_of_freedom():
    planar = generate(scenario("drive")).ground_truth
    assert np.all(planar.world_T_imu[:, 2, 3] == 0.0)
    assert np.allclose(planar.angular_velocity_imu[:, :2], 0.0, atol=1e-12)
    # a car does not slide: lateral velocity is tiny next to the speed even in turns
    assert np.max(np.abs(planar.linear_velocity_imu[:, 1:])) < 1e-3 * np.max(planar.linear_velocity_imu[:, 0])
    assert np.max(np.abs(planar.angular_velocity_imu[:, 2])) > 0.05
    stopped = np.linalg.norm(planar.linear_velocity_imu, axis=1) < 1e-9
    assert stopped.any(), "stop_probability = 1 must produce standstill frames"
    aerial = generate(scenario("helix")).ground_truth
    u = np.concatenate([aerial.linear_velocity_imu, aerial.angular_velocity_imu], axis=1)
    peak = np.max(np.abs(u), axis=0)
    assert np.all(peak > 2e-2), f"all six twist axes must be excited, peaks {peak}"


def test_loop_revisits_its_start():
    d = generate(load_scenario(SCENARIOS / "loop_small.toml"))
    p = d.ground_truth.world_T_imu[:, :3, 3]
    later = np.linalg.norm(p[d.n_frames // 2 :] - p[0], axis=1)
    assert later.min() < 1.0


@pytest.mark.parametrize("fmt", ["A", "B"])
def test_file_round_trip_keeps_everything(tmp_path, fmt):
    d = generate(
        override(
            load_scenario(SCENARIOS / "loop_small.toml"),
            trajectory__n_frames=120,
            camera__outlier_fraction=0.05,
            imu__bias_walk_w=0.001,
        )
    )
    path = save_dataset(d, tmp_path / "x.npz", format=fmt)
    e = load_dataset(path)
    assert e.format == fmt
    for a, b in [
        (d.timestamps_s, e.timestamps_s),
        (d.twists_imu, e.twists_imu),
        (d.observations.z_px, e.observations.z_px),
        (d.observations.landmark, e.observations.landmark),
        (d.ground_truth.world_T_imu, e.ground_truth.world_T_imu),
        (d.ground_truth.m_world, e.ground_truth.m_world),
        (d.ground_truth.outlier, e.ground_truth.outlier),
        (d.ground_truth.bias_angular_velocity, e.ground_truth.bias_angular_velocity),
        (d.noise.sigma_pixel, e.noise.sigma_pixel),
        (d.camera.imu_T_cam, e.camera.imu_T_cam),
    ]:
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    assert e.scenario_toml == d.scenario_toml and e.seed == d.seed
    with np.load(path, allow_pickle=False) as f:
        keys = set(f.files)
    real = {"time_stamps", "features", "linear_velocity", "K", "b"} | (
        {"imu_T_cam", "angular_velocity"} if fmt == "B" else {"cam_T_imu", "rotational_velocity"}
    )
    assert real <= keys


def test_mirrored_extrinsic_option_stores_the_real_files_quirk():
    s = scenario("loop", n_frames=40)
    plain = generate(s)
    mirror = generate(override(s, camera__mirror_stored_extrinsic=True))
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    np.testing.assert_allclose(mirror.camera.imu_T_cam, flip @ plain.camera.imu_T_cam, atol=0)
    np.testing.assert_array_equal(mirror.observations.z_px, plain.observations.z_px)
