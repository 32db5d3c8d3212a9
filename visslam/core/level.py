"""The level (heading-only) frame of a pose and body velocities from level-frame ones.

A pose's level frame is the IMU frame with roll and pitch removed: ``world_R_level = Rz(yaw)``
with ``yaw = atan2(R[1, 0], R[0, 0])``, the heading of the body x axis in the horizontal plane
(world z up). With ``world_R_imu = Rz(yaw) R_tilt``, a velocity measured in the level frame
(KITTI's OXTS ``vf, vl, vu``: parallel to the earth's surface) is the body velocity

    v_body = world_R_imu' Rz(yaw) v_level = R_tilt' v_level.

Its Jacobian with respect to the right-perturbation rotation error ``R_true = R exp(phi^)``:
``exp(-phi^) R' Rz(yaw + dyaw) v_level = v_body + v_body^ phi + R' Rz(yaw) (e3^ v_level) dyaw``
and, from the first column ``c = R e1`` moving by ``dc = -R e1^ phi``,
``dyaw = e3' (c x dc) / |c_xy|^2 = (R' e3 - R[2, 0] e1)' phi / (1 - R[2, 0]^2)``, so

    d v_body / d phi = v_body^ + R' Rz(yaw) (e3 x v_level) g',  g = (R' e3 - R[2, 0] e1) / (1 - R[2, 0]^2).

A rotation about world z (``phi = R' e3 alpha``) leaves ``v_body`` unchanged (the Jacobian
annihilates it): heading stays unobservable, roll and pitch do not.
Every function batches over leading axes.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visslam.core import so3

# Below this |c_xy|^2 = cos(pitch)^2 (pitch within 0.06 deg of +-90 deg) the heading is
# undefined; the yaw derivative is clipped there instead of dividing by zero.
MIN_COS2_PITCH = 1e-6


def yaw(world_R_imu: ArrayLike) -> NDArray[np.float64]:
    """Heading ``atan2(R[1, 0], R[0, 0])`` (rad) of rotations (..., 3, 3)."""
    R = np.asarray(world_R_imu, dtype=np.float64)
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def rz(angle: ArrayLike) -> NDArray[np.float64]:
    """Rotations (..., 3, 3) about z by ``angle`` (...)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def level_rotation(world_R_imu: ArrayLike) -> NDArray[np.float64]:
    """``world_R_level = Rz(yaw)`` (..., 3, 3) of rotations (..., 3, 3)."""
    return rz(yaw(world_R_imu))


def level_to_body(world_R_imu: ArrayLike) -> NDArray[np.float64]:
    """``imu_R_level = world_R_imu' Rz(yaw)`` (..., 3, 3): maps level-frame vectors to the body frame."""
    R = np.asarray(world_R_imu, dtype=np.float64)
    return np.swapaxes(R, -1, -2) @ level_rotation(R)


def body_velocity(world_R_imu: ArrayLike, v_level: ArrayLike) -> NDArray[np.float64]:
    """``v_body = world_R_imu' Rz(yaw) v_level`` (..., 3); rotations (..., 3, 3), v_level (..., 3)."""
    C = level_to_body(world_R_imu)
    return np.einsum("...ij,...j->...i", C, np.asarray(v_level, dtype=np.float64))


def level_velocity(world_R_imu: ArrayLike, v_body: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`body_velocity`: ``v_level = Rz(yaw)' world_R_imu v_body`` (..., 3)."""
    C = level_to_body(world_R_imu)
    return np.einsum("...ji,...j->...i", C, np.asarray(v_body, dtype=np.float64))


def body_velocity_jacobian(world_R_imu: ArrayLike, v_level: ArrayLike) -> NDArray[np.float64]:
    """``d v_body / d phi`` (..., 3, 3) for the right perturbation ``R exp(phi^)`` (module docstring).

    Parameters
    ----------
    world_R_imu : (..., 3, 3)
    v_level : (..., 3) velocity in the level frame
    """
    R = np.asarray(world_R_imu, dtype=np.float64)
    v = np.asarray(v_level, dtype=np.float64)
    Rt = np.swapaxes(R, -1, -2)
    C = Rt @ level_rotation(R)
    v_body = np.einsum("...ij,...j->...i", C, v)
    r20 = R[..., 2, 0]
    g = Rt[..., :, 2] - r20[..., None] * np.array([1.0, 0.0, 0.0])  # R' e3 - R20 e1
    g = g / np.maximum(1.0 - r20 * r20, MIN_COS2_PITCH)[..., None]
    e3_x_v = np.stack([-v[..., 1], v[..., 0], np.zeros_like(v[..., 0])], axis=-1)  # e3 x v_level
    turn = np.einsum("...ij,...j->...i", C, e3_x_v)  # d v_body / d yaw
    return so3.hat(v_body) + turn[..., :, None] * g[..., None, :]


def body_velocity_and_jacobian(world_R_imu: NDArray, v_level: NDArray) -> tuple[NDArray, NDArray]:
    """One pose's ``v_body`` (3,) and ``d v_body / d phi`` (3, 3): :func:`body_velocity` and
    :func:`body_velocity_jacobian` for a single (3, 3) rotation, without the batching overhead
    (the batch's between factors call it once per step and linearization)."""
    R = world_R_imu
    c, s = R[0, 0], R[1, 0]
    h = math.hypot(c, s)
    c, s = (c / h, s / h) if h > 0 else (1.0, 0.0)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    C = R.T @ Rz
    v_body = C @ v_level
    r20 = R[2, 0]
    g = R[2].copy()  # R' e3
    g[0] -= r20
    g /= max(1.0 - r20 * r20, MIN_COS2_PITCH)
    turn = C @ np.array([-v_level[1], v_level[0], 0.0])
    x, y, z = v_body
    J = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]) + np.outer(turn, g)
    return v_body, J
