"""Laws of the SO(3)/SE(3) module over generated inputs, near-zero and near-pi included."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given
from hypothesis import strategies as st

from visslam.core import se3, so3

finite = st.floats(-1.0, 1.0, allow_nan=False)
direction = st.tuples(finite, finite, finite).filter(lambda d: np.linalg.norm(d) > 1e-3)
# Angles spanning the Taylor branch, the closed form, and the near-pi branch (below pi).
angle = st.one_of(
    st.floats(0.0, 1e-6), st.floats(1e-6, 2e-2), st.floats(2e-2, 3.0),
    st.floats(np.pi - 1e-3, np.pi - 1e-9),
)
translation = st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10))


@st.composite
def twists(draw) -> np.ndarray:
    d = np.array(draw(direction))
    w = d / np.linalg.norm(d) * draw(angle)
    return np.concatenate([np.array(draw(translation)), w])


def poses():
    return twists().map(se3.exp)


@given(twists())
def test_log_exp_bijective(u):
    assert np.allclose(se3.log(se3.exp(u)), u, atol=1e-8 * max(1.0, np.linalg.norm(u)))


@given(poses())
def test_exp_log_bijective(T):
    assert np.allclose(se3.exp(se3.log(T)), T, atol=1e-9)


@given(twists())
def test_so3_log_exp_bijective(u):
    w = u[3:]
    assert np.allclose(so3.log(so3.exp(w)), w, atol=1e-8)


@pytest.mark.slow
@given(twists())
def test_exp_matches_expm(u):
    assert np.allclose(se3.exp(u), scipy.linalg.expm(se3.hat(u)), atol=1e-10)


@given(twists())
def test_exp_is_rigid(u):
    assert se3.is_rigid(se3.exp(u), atol=1e-9)


@given(poses(), twists())
def test_adjoint(T, x):
    lhs = T @ se3.exp(x) @ se3.inverse(T)
    assert np.allclose(lhs, se3.exp(se3.adjoint(T) @ x), atol=1e-8 * max(1.0, np.abs(lhs).max()))


@given(twists(), twists())
def test_curlyhat_is_lie_bracket(a, b):
    A, B = se3.hat(a), se3.hat(b)
    assert np.allclose(se3.hat(se3.curlyhat(a) @ b), A @ B - B @ A, atol=1e-9)


@pytest.mark.slow
@given(twists(), st.floats(1e-3, 0.5))
def test_transition_matches_expm_of_curlyhat(u, tau):
    expected = scipy.linalg.expm(-tau * se3.curlyhat(u))
    assert np.allclose(se3.transition(u, tau), expected, atol=1e-9 * max(1.0, np.abs(expected).max()))


@given(poses())
def test_inverse(T):
    assert np.allclose(se3.inverse(T) @ T, np.eye(4), atol=1e-9)


@given(twists(), st.tuples(finite, finite, finite, st.floats(0.1, 2.0)))
def test_odot(u, s):
    s = np.array(s)
    assert np.allclose(se3.hat(u) @ s, se3.odot(s) @ u, atol=1e-12)


@given(twists())
def test_hat_vee_inverse(u):
    assert np.array_equal(se3.vee(se3.hat(u)), u)
    assert np.array_equal(so3.vee(so3.hat(u[3:])), u[3:])


@given(twists())
def test_left_jacobian_inverse(u):
    w = u[3:]
    assert np.allclose(so3.left_jacobian_inverse(w) @ so3.left_jacobian(w), np.eye(3), atol=1e-9)


def test_log_at_exactly_pi_returns_angle_pi():
    for axis in np.eye(3):
        w = so3.log(so3.exp(np.pi * axis))
        assert np.isclose(np.linalg.norm(w), np.pi)
        assert np.allclose(np.abs(w), np.pi * axis, atol=1e-12)


def test_batched_equals_looped():
    rng = np.random.default_rng(7)
    u = rng.normal(size=(5, 7, 6))
    u[0, 0, 3:] = 0.0  # exact zero angle inside a batch
    u[1, 0, 3:] = [0.0, 0.0, np.pi - 1e-6]  # near pi inside a batch
    T = se3.exp(u)
    looped = np.array([[se3.exp(x) for x in row] for row in u])
    assert np.allclose(T, looped, rtol=0, atol=1e-15)
    assert np.allclose(se3.log(T), np.array([[se3.log(t) for t in row] for row in T]), rtol=0, atol=1e-15)
    assert np.allclose(se3.adjoint(T), np.array([[se3.adjoint(t) for t in row] for row in T]), rtol=0, atol=1e-15)
    assert np.array_equal(se3.curlyhat(u), np.array([[se3.curlyhat(x) for x in row] for row in u]))
    assert np.allclose(se3.inverse(T), np.array([[se3.inverse(t) for t in row] for row in T]), rtol=0, atol=1e-15)
