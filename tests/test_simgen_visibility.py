"""Visibility rules of simgen: images, disparity, contiguous tracks, occlusion by meshes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from simgen.generate import generate, stereo_camera
from simgen.scenario import load_scenario, noiseless, override
from simgen.visibility import visible_pairs
from visslam.core.stereo import camera_points, observe
from visslam.io.npz import save_dataset

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
LOOP = load_scenario(SCENARIOS / "loop_small.toml")


def assert_invariants(d, scenario) -> None:
    """Every documented invariant of a generated dataset."""
    cam, tr = scenario.camera, scenario.tracks
    o, gt = d.observations, d.ground_truth
    # visibility holds for the true projections of inliers and for the outlier tuples themselves
    z_true = observe(d.camera, gt.world_T_imu[o.frame], gt.m_world[o.landmark])
    z = np.where(gt.outlier[:, None], o.z_px, z_true)
    assert np.all((z[:, [0, 2]] >= 0) & (z[:, [0, 2]] < cam.width_px))
    assert np.all((z[:, [1, 3]] >= 0) & (z[:, [1, 3]] < cam.height_px))
    assert np.all(z[:, 0] - z[:, 2] >= cam.min_disparity_px)
    q_depth = camera_points(d.camera, gt.world_T_imu[o.frame], gt.m_world[o.landmark])[:, 2]
    assert np.all(q_depth > cam.min_depth_m)
    centre = (gt.world_T_imu[o.frame] @ d.camera.imu_T_cam)[:, :3, 3]
    dist = np.linalg.norm(gt.m_world[o.landmark] - centre, axis=1)
    far_range = scenario.landmarks.far_max_range_m if scenario.landmarks.far_density_per_m > 0 else 0.0
    assert np.all(dist <= max(cam.max_range_m, far_range))
    # each column: one contiguous run; columns sorted by first frame; no empty column
    M = d.n_landmarks
    counts = np.bincount(o.landmark, minlength=M)
    assert np.all(counts >= 1)
    first = np.full(M, np.iinfo(np.int64).max)
    last = np.full(M, -1)
    np.minimum.at(first, o.landmark, o.frame)
    np.maximum.at(last, o.landmark, o.frame)
    assert np.array_equal(last - first + 1, counts), "a column has a gap in its run"
    assert np.all(np.diff(first) >= 0), "columns not sorted by first frame"
    if tr.max_length_frames:
        assert counts.max() <= tr.max_length_frames
    if tr.max_per_frame:
        assert o.per_frame_counts().max() <= tr.max_per_frame
    assert gt.outlier.sum() == round(cam.outlier_fraction * len(o))


def test_presets_satisfy_invariants_and_dense_minus_one_convention(tmp_path):
    d = generate(LOOP)
    assert_invariants(d, LOOP)
    path = save_dataset(d, tmp_path / "x.npz")
    with np.load(path, allow_pickle=False) as f:
        F = f["features"]
    missing = F == -1.0
    assert np.array_equal(missing.all(axis=0), missing.any(axis=0)), "-1 must be in all four rows or none"
    assert (~missing[0]).sum() == len(d.observations)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    kind=st.sampled_from(["loop", "figure8", "drive", "helix"]),
    density=st.floats(0.3, 3.0),
    sigma=st.floats(0.0, 3.0),
    outliers=st.floats(0.0, 0.3),
    dropout=st.floats(0.0, 0.5),
    max_len=st.integers(0, 40),
    cap=st.integers(0, 60),
    dropout_cv=st.sampled_from([0.0, 1.0]),
    min_disp=st.floats(0.0, 5.0),
    far=st.sampled_from([0.0, 0.1]),
    seed=st.integers(0, 2**32),
)
def test_invariants_hold_over_scenario_parameters(
    kind, density, sigma, outliers, dropout, dropout_cv, max_len, cap, min_disp, far, seed
):
    s = override(
        LOOP,
        trajectory__kind=kind,
        trajectory__n_frames=80,
        landmarks__corridor_density_per_m=density,
        landmarks__height_m=[-8.0, 8.0],
        camera__noise_sigma_px=sigma,
        camera__outlier_fraction=outliers,
        camera__min_disparity_px=min_disp,
        landmarks__far_density_per_m=far,
        landmarks__far_lateral_m=[40.0, 120.0],
        landmarks__far_max_range_m=150.0,
        tracks__dropout_probability=dropout,
        tracks__dropout_variation=dropout_cv,
        tracks__max_length_frames=max_len,
        tracks__max_per_frame=cap,
        seed=seed,
    )
    assert_invariants(generate(s), s)


def test_noiseless_observations_satisfy_the_visibility_rules_themselves():
    s = noiseless(LOOP)
    d = generate(s)
    z = d.observations.z_px
    assert np.all((z[:, [0, 2]] >= 0) & (z[:, [0, 2]] < s.camera.width_px))
    assert np.all(z[:, 0] - z[:, 2] >= s.camera.min_disparity_px)


def test_each_landmark_has_its_own_range():
    # two points straight ahead at 120 m; only the one whose range reaches it is seen
    s = noiseless(override(LOOP, trajectory__n_frames=3))
    cam = stereo_camera(s.camera)
    T = np.repeat(np.eye(4)[None], 3, axis=0)
    m = np.array([[120.0, 1.0, 0.0], [120.0, -1.0, 0.0], [30.0, 0.0, 0.0]])
    kw = {"width": 1408, "height": 377, "min_depth": 1.0, "min_disparity": 0.5}
    frame, landmark, _ = visible_pairs(cam, T, m, max_range=np.array([100.0, 150.0, 100.0]), **kw)
    assert sorted(set(landmark.tolist())) == [1, 2] and len(frame) == 6
    _, landmark, _ = visible_pairs(cam, T, m, max_range=100.0, **kw)
    assert sorted(set(landmark.tolist())) == [2]


def test_far_scenery_is_seen_beyond_the_camera_range_and_only_it():
    s = override(
        LOOP,
        trajectory__n_frames=60,
        landmarks__far_density_per_m=1.0,
        landmarks__far_lateral_m=[60.0, 200.0],
        tracks__max_per_frame=0,
        landmarks__far_max_range_m=300.0,
    )
    worlds: list = []
    d = generate(s, world_out=worlds)
    o, gt = d.observations, d.ground_truth
    centre = (gt.world_T_imu[o.frame] @ d.camera.imu_T_cam)[:, :3, 3]
    dist = np.linalg.norm(gt.m_world[o.landmark] - centre, axis=1)
    beyond = dist > s.camera.max_range_m
    assert beyond.sum() > 50 and np.all(dist <= 300.0)
    # only far-scenery points (at least 60 m from the path) are seen beyond the camera range
    far = set(map(tuple, worlds[0].m_world[worlds[0].range_m == 300.0]))
    assert all(tuple(p) in far for p in gt.m_world[o.landmark[beyond]])
    assert_invariants(d, s)


def _wall_scenario(tmp_path: Path, with_wall: bool, ext: str):
    text = """
seed = 0
[trajectory]
kind = "drive"
n_frames = 30
speed_mps = 1.0
profile = [[0.0, 1.0, 0.0]]
[landmarks]
corridor_density_per_m = 0.0
occlusion = true
points_m = [[30.0, 0.0, 0.0], [30.0, 20.0, 0.0]]
{mesh}
[camera]
noise_sigma_px = 0.0
"""
    mesh_line = ""
    if with_wall:
        wall = trimesh.creation.box(extents=(0.2, 10.0, 10.0))
        wall.apply_translation([15.0, 0.0, 0.0])
        wall.export(tmp_path / f"wall.{ext}")
        mesh_line = f'mesh_file = "wall.{ext}"\nsurface_density_per_m2 = 0.0'
    path = tmp_path / "wall.toml"
    path.write_text(text.format(mesh=mesh_line))
    return load_scenario(path)


@pytest.mark.parametrize("ext", ["stl", "obj", "ply", "glb"])
def test_landmark_behind_a_wall_is_never_observed(tmp_path, ext):
    open_d = generate(_wall_scenario(tmp_path, False, ext))
    walled = generate(_wall_scenario(tmp_path, True, ext))

    # column -> physical point: the hidden one is straight ahead (y = 0), the control at y = 20
    def frames_seen(d, y):
        o, m = d.observations, d.ground_truth.m_world
        return int(np.sum(np.isclose(m[o.landmark, 1], y)))

    assert frames_seen(open_d, 0.0) == 30 and frames_seen(open_d, 20.0) == 30
    assert frames_seen(walled, 0.0) == 0
    assert frames_seen(walled, 20.0) == 30


def test_embree_and_triangle_intersectors_agree():
    pytest.importorskip("embreex")
    s = override(
        load_scenario(SCENARIOS / "urban_canyon.toml"), trajectory__n_frames=25, landmarks__extend_m=20.0
    )
    worlds = []
    generate(s, world_out=worlds)
    w = worlds[0]
    T = generate(s).ground_truth.world_T_imu
    cam = stereo_camera(s.camera)
    kw = {
        "width": s.camera.width_px,
        "height": s.camera.height_px,
        "min_depth": s.camera.min_depth_m,
        "max_range": s.camera.max_range_m,
        "min_disparity": s.camera.min_disparity_px,
        "mesh": w.mesh,
    }
    fast = visible_pairs(cam, T, w.m_world, use_embree=True, **kw)
    slow = visible_pairs(cam, T, w.m_world, use_embree=False, **kw)
    none = visible_pairs(cam, T, w.m_world, **{**kw, "mesh": None})
    assert len(fast[0]) < 0.9 * len(none[0]), "the canyon must hide a good share of candidates"
    pairs = lambda r: set(zip(r[0].tolist(), r[1].tolist()))
    assert len(pairs(fast) ^ pairs(slow)) <= 0.001 * len(fast[0])
