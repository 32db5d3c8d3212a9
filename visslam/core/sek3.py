"""The group SE_{1+K}(3) of a pose and K points: ``X = (R, p, m_1..m_K)``, for invariant filters.

As a matrix ``X = [[R, p, m_1 .. m_K], [0, I_{1+K}]]`` of size ``4 + K``; the product acts on the
points like a rigid motion, so ``X_a X_b = (R_a R_b, R_a p_b + p_a, R_a m_b + m_a)``.

Tangent vectors use the course's order, translation first: ``xi = [rho; phi; rho_1; ..; rho_K]``
(``3 + 3 + 3K``); the first six entries are an SE(3) twist ``[v; w]`` in the course's convention,
so the pose part of :func:`exp` is :func:`visslam.core.se3.exp`.

- ``exp(xi) = (exp(phi^), J phi-left rho, J rho_1, .., J rho_K)`` with ``J`` the SO(3) left Jacobian;
- ``Ad(X) xi = (R rho + p^ R phi, R phi, R rho_j + m_j^ R phi)``, so that ``X exp(xi) X^-1 = exp(Ad(X) xi)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visslam.core import so3


def dimension(n_points: int) -> int:
    """Tangent dimension ``6 + 3K`` of SE_{1+K}(3)."""
    return 6 + 3 * int(n_points)


def as_matrix(world_T_imu: ArrayLike, m_world: ArrayLike) -> NDArray[np.float64]:
    """``(4 + K, 4 + K)`` matrix of the element (pose (4, 4), points (K, 3))."""
    T = np.asarray(world_T_imu, dtype=np.float64)
    m = np.asarray(m_world, dtype=np.float64).reshape(-1, 3)
    K = m.shape[0]
    X = np.eye(4 + K)
    X[:3, :3], X[:3, 3] = T[:3, :3], T[:3, 3]
    X[:3, 4:] = m.T
    return X


def from_matrix(X: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Inverse of :func:`as_matrix`: pose (4, 4) and points (K, 3)."""
    X = np.asarray(X, dtype=np.float64)
    T = np.eye(4)
    T[:3, :4] = X[:3, :4]
    return T, X[:3, 4:].T.copy()


def hat(xi: ArrayLike) -> NDArray[np.float64]:
    """Lie algebra element ``(4 + K, 4 + K)`` of a tangent vector (6 + 3K,)."""
    xi = np.asarray(xi, dtype=np.float64)
    K = (xi.shape[0] - 6) // 3
    A = np.zeros((4 + K, 4 + K))
    A[:3, :3] = so3.hat(xi[3:6])
    A[:3, 3] = xi[:3]
    A[:3, 4:] = xi[6:].reshape(K, 3).T
    return A


def exp(xi: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closed-form exponential, returned as (pose (4, 4), points (K, 3)).

    Parameters
    ----------
    xi : (6 + 3K,) tangent vector ``[rho; phi; rho_1..rho_K]``
    """
    xi = np.asarray(xi, dtype=np.float64)
    phi = xi[3:6]
    J = so3.left_jacobian(phi)
    T = np.eye(4)
    T[:3, :3] = so3.exp(phi)
    T[:3, 3] = J @ xi[:3]
    return T, xi[6:].reshape(-1, 3) @ J.T


def retract_left(
    world_T_imu: ArrayLike, m_world: ArrayLike, xi: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``exp(xi) X``: the update of a right-invariant filter, as new (pose (4, 4), points (K, 3)).

    Parameters
    ----------
    world_T_imu : (4, 4), m_world : (K, 3), xi : (6 + 3K,)
    """
    E_T, t_m = exp(xi)
    T = E_T @ np.asarray(world_T_imu, dtype=np.float64)
    E = E_T[:3, :3]
    m = np.asarray(m_world, dtype=np.float64) @ E.T + t_m  # m_j <- E m_j + J rho_j
    return T, m


def adjoint_pose_columns(world_T_imu: ArrayLike, m_world: ArrayLike) -> NDArray[np.float64]:
    """The first six columns of ``Ad(X)`` (6 + 3K, 6): how a body twist ``[v; w]`` of the pose
    moves every coordinate, ``[[R, p^ R], [0, R], [0, m_j^ R]]``."""
    T = np.asarray(world_T_imu, dtype=np.float64)
    m = np.asarray(m_world, dtype=np.float64).reshape(-1, 3)
    R, p = T[:3, :3], T[:3, 3]
    G = np.zeros((6 + 3 * m.shape[0], 6))
    G[:3, :3] = R
    G[:3, 3:] = so3.hat(p) @ R
    G[3:6, 3:] = R
    G[6:, 3:] = (so3.hat(m) @ R).reshape(-1, 3)
    return G


def adjoint(world_T_imu: ArrayLike, m_world: ArrayLike) -> NDArray[np.float64]:
    """``Ad(X)`` (6 + 3K, 6 + 3K), ``X exp(xi^) X^-1 = exp((Ad(X) xi)^)``."""
    m = np.asarray(m_world, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(world_T_imu, dtype=np.float64)[:3, :3]
    A = np.zeros((dimension(m.shape[0]),) * 2)
    A[:, :6] = adjoint_pose_columns(world_T_imu, m)
    for j in range(m.shape[0]):
        A[6 + 3 * j:9 + 3 * j, 6 + 3 * j:9 + 3 * j] = R
    return A
