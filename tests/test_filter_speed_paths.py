"""The faster paths of the filter give what the plain ones give (issue 18, speed).

- the run-sliced copies of rows and columns (:mod:`visslam.filter.submatrix`) equal fancy indexing;
- each variant's batched map conversion (``landmark_moments``, what the filter calls at the end on
  every marginalized landmark) equals its state methods on the state it was taken from, and the
  interface's generic one-state-per-landmark definition (with a companion: a landmark converted
  with another one's block is caught).
"""

from __future__ import annotations

import numpy as np
import pytest

from visslam.core import se3
from visslam.filter.layout import POSE
from visslam.filter.state import JointState
from visslam.filter.submatrix import take_cols, take_rows_cols
from visslam.filter.variants import get_variant
from visslam.filter.variants.base import SlamVariant

COMBOS = [(v, c) for v in ("ekf", "fej", "inekf") for c in ("cartesian", "inverse_depth")]


def test_run_sliced_copies_equal_fancy_indexing():
    rng = np.random.default_rng(0)
    for n in (6, 15, 60, 195):
        P = rng.normal(size=(n, n))
        for _ in range(30):
            keep = rng.random(n) < rng.choice([0.3, 0.97])  # many short runs, or a few long ones
            idx = np.flatnonzero(keep)
            np.testing.assert_array_equal(take_rows_cols(P, idx), P[np.ix_(idx, idx)])
            np.testing.assert_array_equal(take_cols(P[:7], idx), P[:7][:, idx])


def random_state(variant, rng, A=5) -> JointState:
    """A pose and A landmarks (chart coordinates; anchors for the inverse-depth chart, first
    estimates for fej) with a random positive definite joint covariance."""
    mu = se3.exp(rng.normal(size=6))
    X = rng.normal(size=(6 + 3 * A, 6 + 3 * A))
    P = 1e-2 * (X @ X.T) + 1e-3 * np.eye(6 + 3 * A)
    P = 0.5 * (P + P.T)
    data = {}
    if variant.chart is not None and variant.chart.name == "inverse_depth":
        theta = np.column_stack([rng.normal(scale=0.3, size=(A, 2)), rng.uniform(0.02, 0.5, size=A)])
        data["anchors"] = se3.exp(rng.normal(size=(A, 6)))
    else:
        theta = rng.normal(scale=10.0, size=(A, 3))
    if variant.name == "fej":
        data["m_lin"] = theta + 0.01
    return JointState(mu, np.arange(A), theta, P, data)


def snapshot(state: JointState, rows):
    """The blocks the filter keeps of the landmarks ``rows`` at their marginalization."""
    P, lm = state.P, state.layout.landmark_columns(rows)
    K = len(rows)
    return (np.repeat(state.world_T_imu[None], K, axis=0), state.m_world[rows],
            {k: v[rows] for k, v in state.landmark_data.items()}, np.repeat(P[POSE, POSE][None], K, axis=0),
            np.ascontiguousarray(P[POSE][:, lm].transpose(1, 0, 2)), P[lm[:, :, None], lm[:, None, :]])


@pytest.mark.parametrize("name,chart", COMBOS)
def test_batched_map_conversion_equals_the_state_methods(name, chart):
    rng = np.random.default_rng(3)
    var = get_variant(name, chart)
    s = random_state(var, rng)
    rows = np.array([0, 2, 3])
    batched = var.landmark_moments(*snapshot(s, rows))
    generic = SlamVariant.landmark_moments(var, *snapshot(s, rows))
    plain = (var.landmark_points(s)[rows], var.landmark_covariances(s)[rows], var.landmark_chart_covariances(s)[rows])
    for b, g, p in zip(batched, generic, plain):
        assert np.all(np.isfinite(b))
        np.testing.assert_allclose(b, p, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(g, p, rtol=1e-12, atol=1e-14)
    # companion: a landmark converted with another one's own block is caught
    wrong = list(snapshot(s, rows))
    wrong[5] = wrong[5][::-1].copy()
    assert not np.allclose(var.landmark_moments(*wrong)[1], plain[1], rtol=1e-6)
