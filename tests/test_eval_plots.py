"""Geometry behind the plots: 3-sigma ellipse axes and the envelope of world position errors."""

from __future__ import annotations

import numpy as np
import pytest

from visslam.core import se3
from visslam.plot.landmark_errors import ellipse_axes
from visslam.plot.pose_errors import error_envelopes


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


ENVELOPE_SAMPLES = 20_000


def sampled_errors_and_envelopes(samples: int = ENVELOPE_SAMPLES):
    """World position errors and rotation errors (samples, 3) of poses drawn around one estimate,
    with the envelopes ``error_envelopes`` claims for them, and the covariance P (6, 6)."""
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    P = (A @ A.T + np.eye(6)) * 1e-6  # small: first order holds
    mu = np.broadcast_to(se3.exp(np.array([3.0, -1.0, 2.0, 0.3, -0.5, 1.2])), (samples, 4, 4))
    xi = rng.normal(size=(samples, 6)) @ np.linalg.cholesky(P).T
    truth = mu @ se3.exp(xi)  # T_true = mu exp(xi^)
    sig_p, sig_w = error_envelopes(mu, np.broadcast_to(P, (samples, 6, 6)))
    return truth[:, :3, 3] - mu[:, :3, 3], xi[:, 3:], sig_p[0], sig_w[0], P


def test_error_envelopes_match_the_spread_of_sampled_errors():
    dp, dw, sig_p, sig_w, P = sampled_errors_and_envelopes()
    np.testing.assert_allclose(dp.std(axis=0), sig_p, rtol=0.03)
    np.testing.assert_allclose(dw.std(axis=0), sig_w, rtol=0.03)
    # the world envelope is not the body one: the rotation of the estimate matters
    assert not np.allclose(sig_p, np.sqrt(np.diag(P)[:3]), rtol=0.1)
