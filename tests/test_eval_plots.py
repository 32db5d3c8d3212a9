"""Geometry behind the plots: 3-sigma ellipse axes and the envelope of world position errors."""

from __future__ import annotations

import numpy as np
import pytest

from visslam.plot.landmark_errors import ellipse_axes


def test_ellipse_axes_of_known_covariances():
    c, s = np.cos(0.5), np.sin(0.5)
    R = np.array([[c, -s], [s, c]])
    cov = np.stack([np.diag([4.0, 1.0]), R @ np.diag([9.0, 0.25]) @ R.T])
    w, h, ang = ellipse_axes(cov, n_sigma=3.0)
    np.testing.assert_allclose(w, [12.0, 18.0])
    np.testing.assert_allclose(h, [6.0, 3.0])
    assert ang[0] % 180 == pytest.approx(0.0, abs=1e-9)
    assert ang[1] % 180 == pytest.approx(np.degrees(0.5))


def test_ellipse_axes_clip_tiny_negative_eigenvalues():
    w, h, _ = ellipse_axes(np.array([[[1.0, 0.0], [0.0, -1e-18]]]))
    assert np.isfinite(w).all() and h[0] == 0.0
