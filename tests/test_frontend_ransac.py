"""RANSAC between consecutive frames removes injected mismatches and keeps the good matches,
also in the degenerate cases (too few points, no motion, pure rotation)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from visslam.frontend.params import RansacParams
from visslam.frontend.ransac import epipolar_inliers

K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])
SIZE = np.array([640.0, 480.0])


def project(p_cam: np.ndarray) -> np.ndarray:
    q = p_cam @ K.T
    return q[:, :2] / q[:, 2:3]


def two_views(rng: np.random.Generator, n: int, R: np.ndarray, t: np.ndarray, noise_px: float = 0.2):
    """Points seen by camera 0 (identity) and camera 1 (``p1 = R p0 + t``), both in the image."""
    pts = np.column_stack([rng.uniform(-12, 12, 4 * n), rng.uniform(-6, 6, 4 * n), rng.uniform(6, 40, 4 * n)])
    x0, x1 = project(pts), project(pts @ R.T + t)
    inside = np.all((x0 >= 0) & (x0 < SIZE) & (x1 >= 0) & (x1 < SIZE), axis=1)
    x0, x1 = x0[inside][:n], x1[inside][:n]
    return ((x0 + rng.normal(0, noise_px, x0.shape)).astype(np.float32),
            (x1 + rng.normal(0, noise_px, x1.shape)).astype(np.float32))


def epipolar_distance(x0: np.ndarray, x1: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Distance (px) of x1 from the true epipolar line of x0."""
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Ki = np.linalg.inv(K)
    F = Ki.T @ tx @ R @ Ki
    h0 = np.column_stack([x0, np.ones(len(x0))])
    h1 = np.column_stack([x1, np.ones(len(x1))])
    lines = h0 @ F.T
    return np.abs(np.sum(lines * h1, axis=1)) / np.linalg.norm(lines[:, :2], axis=1)


def inject(rng: np.random.Generator, x1: np.ndarray, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Replace a fraction of the second view's points by random image positions (mismatches)."""
    bad = np.zeros(len(x1), bool)
    bad[rng.choice(len(x1), int(fraction * len(x1)), replace=False)] = True
    out = x1.copy()
    out[bad] = rng.uniform([0, 0], SIZE, (bad.sum(), 2)).astype(np.float32)
    return out, bad


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_injected_mismatches_are_removed_and_good_matches_kept(seed):
    rng = np.random.default_rng(seed)
    R = Rotation.from_euler("xyz", [0.5, 2.0, 0.3], degrees=True).as_matrix()
    t = np.array([0.3, 0.05, 1.0])
    x0, x1 = two_views(rng, 200, R, t)
    x1_bad, bad = inject(rng, x1, 0.25)
    res = epipolar_inliers(x0, x1_bad, RansacParams(threshold_px=1.0))
    assert res.model == "fundamental"
    far = bad & (epipolar_distance(x0, x1_bad, R, t) > 3.0)  # a mismatch near its epipolar line is undetectable
    assert far.sum() > 0.8 * bad.sum()
    assert not res.inliers[far].any()
    assert res.inliers[~bad].mean() > 0.95


def test_without_ransac_the_mismatches_would_stay():
    """The check above can fail: a threshold too loose to separate lets the mismatches through."""
    rng = np.random.default_rng(0)
    R = Rotation.from_euler("y", 2.0, degrees=True).as_matrix()
    x0, x1 = two_views(rng, 200, R, np.array([0.3, 0.05, 1.0]))
    x1_bad, bad = inject(rng, x1, 0.25)
    res = epipolar_inliers(x0, x1_bad, RansacParams(threshold_px=1000.0))
    assert res.inliers[bad].mean() > 0.9


def test_too_few_points_keeps_all():
    rng = np.random.default_rng(3)
    x0, x1 = two_views(rng, 10, np.eye(3), np.array([0.2, 0.0, 1.0]))
    res = epipolar_inliers(x0, x1, RansacParams(min_points=15))
    assert res.model == "none" and res.inliers.all() and "10 points" in res.reason
    empty = epipolar_inliers(np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32), RansacParams())
    assert empty.inliers.shape == (0,)


def test_no_motion_uses_a_homography_and_still_removes_mismatches():
    rng = np.random.default_rng(4)
    x0 = rng.uniform([0, 0], SIZE, (150, 2)).astype(np.float32)
    x1 = (x0 + rng.normal(0, 0.1, x0.shape)).astype(np.float32)
    bad = np.zeros(150, bool)
    bad[:20] = True
    x1[bad] += rng.uniform(4, 20, (20, 2)).astype(np.float32) * rng.choice([-1, 1], (20, 2))
    res = epipolar_inliers(x0, x1, RansacParams())
    assert res.model == "homography" and "no motion" in res.reason
    assert not res.inliers[bad].any()
    assert res.inliers[~bad].mean() > 0.95


def test_pure_rotation_keeps_the_good_matches():
    rng = np.random.default_rng(5)
    R = Rotation.from_euler("xyz", [1.0, 3.0, 0.5], degrees=True).as_matrix()
    x0, x1 = two_views(rng, 150, R, np.zeros(3))
    res = epipolar_inliers(x0, x1, RansacParams())
    assert res.model == "fundamental"
    assert res.inliers.mean() > 0.95


def test_identical_input_gives_identical_inliers():
    rng = np.random.default_rng(6)
    R = Rotation.from_euler("y", 2.0, degrees=True).as_matrix()
    x0, x1 = two_views(rng, 200, R, np.array([0.3, 0.0, 1.0]), noise_px=0.5)
    x1, _ = inject(rng, x1, 0.3)
    a = epipolar_inliers(x0, x1, RansacParams())
    b = epipolar_inliers(x0.copy(), x1.copy(), RansacParams())
    assert np.array_equal(a.inliers, b.inliers)
