"""Laws of the SE_{1+K}(3) module used by the invariant filter, against matrix exponentials."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st

from visslam.core import se3, sek3

tangents = st.tuples(st.integers(0, 4), st.integers(0, 2**31 - 1), st.floats(1e-6, 2.5))


def random_tangent(K: int, seed: int, scale: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xi = rng.normal(size=6 + 3 * K)
    xi[3:6] *= scale / np.linalg.norm(xi[3:6])
    return xi


def random_element(K: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed + 1)
    T = se3.exp(rng.normal(size=6) * [5, 5, 5, 1, 1, 1])
    return T, rng.normal(scale=10.0, size=(K, 3))


@pytest.mark.slow
@given(tangents)
def test_exp_equals_matrix_exponential(t):
    K, seed, scale = t
    xi = random_tangent(K, seed, scale)
    T, m = sek3.exp(xi)
    assert np.allclose(sek3.as_matrix(T, m), scipy.linalg.expm(sek3.hat(xi)), atol=1e-10)


@given(tangents)
def test_pose_part_of_exp_is_se3_exp(t):
    K, seed, scale = t
    xi = random_tangent(K, seed, scale)
    assert np.allclose(sek3.exp(xi)[0], se3.exp(xi[:6]), atol=1e-12)


@pytest.mark.slow
@given(tangents)
def test_retract_left_is_the_group_product(t):
    K, seed, scale = t
    xi = random_tangent(K, seed, scale)
    T, m = random_element(K, seed)
    T2, m2 = sek3.retract_left(T, m, xi)
    X = scipy.linalg.expm(sek3.hat(xi)) @ sek3.as_matrix(T, m)
    assert np.allclose(sek3.as_matrix(T2, m2), X, atol=1e-9)


@given(tangents)
def test_adjoint(t):
    """X exp(xi^) X^-1 = exp((Ad(X) xi)^)."""
    K, seed, scale = t
    xi = random_tangent(K, seed, scale)
    T, m = random_element(K, seed)
    X = sek3.as_matrix(T, m)
    lhs = X @ sek3.hat(xi) @ np.linalg.inv(X)
    assert np.allclose(lhs, sek3.hat(sek3.adjoint(T, m) @ xi), atol=1e-9)
    assert np.allclose(sek3.adjoint_pose_columns(T, m), sek3.adjoint(T, m)[:, :6])


@given(tangents)
def test_matrix_round_trip(t):
    K, seed, _ = t
    T, m = random_element(K, seed)
    T2, m2 = sek3.from_matrix(sek3.as_matrix(T, m))
    assert np.array_equal(T2, T) and np.array_equal(m2, m)
