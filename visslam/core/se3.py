"""The rigid-motion group SE(3) with twists ordered ``u = [v; w]`` as in the course.

Poses are ``(..., 4, 4)`` homogeneous matrices, twists ``(..., 6)``; every function
batches over leading axes. ``exp`` and ``log`` are closed form (no ``scipy.linalg.expm``);
their small-angle behaviour is inherited from :mod:`visslam.core.so3`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visslam.core import so3


def hat(u: ArrayLike) -> NDArray[np.float64]:
    """Twist ``[v; w]`` (..., 6) -> se(3) matrix ``[[hat(w), v], [0, 0]]`` (..., 4, 4)."""
    u = np.asarray(u, dtype=np.float64)
    X = np.zeros(u.shape[:-1] + (4, 4))
    X[..., :3, :3] = so3.hat(u[..., 3:])
    X[..., :3, 3] = u[..., :3]
    return X


def vee(X: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`hat`: (..., 4, 4) -> (..., 6)."""
    X = np.asarray(X, dtype=np.float64)
    return np.concatenate([X[..., :3, 3], so3.vee(X[..., :3, :3])], axis=-1)


def curlyhat(u: ArrayLike) -> NDArray[np.float64]:
    """The 6x6 adjoint of the Lie algebra, ``ad(u) = [[hat(w), hat(v)], [0, hat(w)]]``.

    Parameters
    ----------
    u : (..., 6) twist ``[v; w]``

    Returns
    -------
    (..., 6, 6), with ``hat(ad(a) b) == hat(a) hat(b) - hat(b) hat(a)``.
    """
    u = np.asarray(u, dtype=np.float64)
    A = np.zeros(u.shape[:-1] + (6, 6))
    Wh = so3.hat(u[..., 3:])
    A[..., :3, :3] = Wh
    A[..., :3, 3:] = so3.hat(u[..., :3])
    A[..., 3:, 3:] = Wh
    return A


def exp(u: ArrayLike) -> NDArray[np.float64]:
    """Exponential map ``T = [[exp(w), J(w) v], [0, 1]]``.

    Parameters
    ----------
    u : (..., 6) twist ``[v; w]``

    Returns
    -------
    (..., 4, 4) pose
    """
    u = np.asarray(u, dtype=np.float64)
    T = np.zeros(u.shape[:-1] + (4, 4))
    R, J = so3.exp_and_left_jacobian(u[..., 3:])
    T[..., :3, :3] = R
    T[..., :3, 3] = np.einsum("...ij,...j->...i", J, u[..., :3])
    T[..., 3, 3] = 1.0
    return T


def log(T: ArrayLike) -> NDArray[np.float64]:
    """Logarithm, rotation angle in ``[0, pi]``: (..., 4, 4) -> (..., 6) twist ``[v; w]``."""
    T = np.asarray(T, dtype=np.float64)
    w = so3.log(T[..., :3, :3])
    v = np.einsum("...ij,...j->...i", so3.left_jacobian_inverse(w), T[..., :3, 3])
    return np.concatenate([v, w], axis=-1)


def inverse(T: ArrayLike) -> NDArray[np.float64]:
    """Closed-form inverse ``[[R^T, -R^T p], [0, 1]]`` of (..., 4, 4) poses."""
    T = np.asarray(T, dtype=np.float64)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Ti = np.zeros_like(T)
    Ti[..., :3, :3] = Rt
    Ti[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    Ti[..., 3, 3] = 1.0
    return Ti


def adjoint(T: ArrayLike) -> NDArray[np.float64]:
    """The 6x6 adjoint ``Ad(T) = [[R, hat(p) R], [0, R]]`` so that
    ``T exp(x^) T^-1 = exp((Ad(T) x)^)``.

    Parameters
    ----------
    T : (..., 4, 4)

    Returns
    -------
    (..., 6, 6)
    """
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., :3, 3:] = so3.hat(T[..., :3, 3]) @ R
    A[..., 3:, 3:] = R
    return A


def odot(s: ArrayLike) -> NDArray[np.float64]:
    """The odot operator: homogeneous point ``s = [p; s4]`` (..., 4) -> (..., 4, 6) with
    ``hat(x) s == odot(s) x``, i.e. ``[[s4 I, -hat(p)], [0, 0]]``."""
    s = np.asarray(s, dtype=np.float64)
    O = np.zeros(s.shape[:-1] + (4, 6))
    O[..., :3, :3] = s[..., 3, None, None] * np.eye(3)
    O[..., :3, 3:] = -so3.hat(s[..., :3])
    return O


def transition(u: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]:
    """Error-state transition ``F = exp(-tau ad(u)) = Ad(exp(-tau u))`` for
    ``T <- T exp(tau u^)`` under right perturbations.

    Parameters
    ----------
    u : (..., 6) twist
    tau : (...) time step (s)

    Returns
    -------
    (..., 6, 6)
    """
    u = np.asarray(u, dtype=np.float64)
    tau = np.asarray(tau, dtype=np.float64)
    return adjoint(exp(-tau[..., None] * u))


def is_rigid(T: ArrayLike, atol: float = 1e-6) -> bool:
    """True when ``T`` (4, 4) is finite with an orthonormal, det +1 rotation and last row
    ``[0, 0, 0, 1]``."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return bool(
        np.allclose(R.T @ R, np.eye(3), atol=atol)
        and abs(np.linalg.det(R) - 1.0) < atol
        and np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=0.0)
    )


def left_jacobian(u: ArrayLike) -> NDArray[np.float64]:
    """SE(3) left Jacobian ``J_l(u)`` (..., 6, 6): ``exp(u + d) ~ exp(J_l(u) d) exp(u)``.

    ``[[J, Q], [0, J]]`` with J the SO(3) left Jacobian of ``w`` and Barfoot's ``Q(v, w)``
    (State Estimation for Robotics, eq. 7.86), in the course's order ``u = [v; w]``.
    """
    u = np.asarray(u, dtype=np.float64)
    v, w = u[..., :3], u[..., 3:]
    t = np.linalg.norm(w, axis=-1)
    small = t < so3.SMALL_ANGLE
    ts = np.where(small, 1.0, t)
    t2 = t * t
    # series of the three coefficients to t^4 near zero (cancellation in the closed forms)
    a = np.where(small, 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0, (ts - np.sin(ts)) / ts**3)
    b = np.where(small, 1.0 / 24.0 - t2 / 720.0 + t2 * t2 / 40320.0,
                 (ts**2 + 2.0 * np.cos(ts) - 2.0) / (2.0 * ts**4))
    c = np.where(small, 1.0 / 120.0 - t2 / 2520.0 + t2 * t2 / 120960.0,
                 (2.0 * ts - 3.0 * np.sin(ts) + ts * np.cos(ts)) / (2.0 * ts**5))
    V, W = so3.hat(v), so3.hat(w)
    WV, VW, WW = W @ V, V @ W, W @ W
    WVW = WV @ W
    Q = (0.5 * V + a[..., None, None] * (WV + VW + WVW)
         + b[..., None, None] * (WW @ V + VW @ W - 3.0 * WVW)
         + c[..., None, None] * (WVW @ W + WW @ V @ W))
    J = so3.left_jacobian(w)
    out = np.zeros(u.shape[:-1] + (6, 6))
    out[..., :3, :3] = J
    out[..., :3, 3:] = Q
    out[..., 3:, 3:] = J
    return out


def right_jacobian(u: ArrayLike) -> NDArray[np.float64]:
    """SE(3) right Jacobian ``J_r(u) = J_l(-u)`` (..., 6, 6): ``exp(u + d) ~ exp(u) exp(J_r(u) d)``."""
    return left_jacobian(-np.asarray(u, dtype=np.float64))
