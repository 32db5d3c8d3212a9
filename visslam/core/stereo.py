"""Rectified stereo camera: the course's 4x4 matrix ``M``, projection, Jacobians, triangulation.

Observation model (course): ``z = M pi(cam_T_imu inv(world_T_imu) m)`` with
``z = [uL, vL, uR, vR]`` in pixels and ``pi(q) = q / q[2]``. Pose Jacobians use the right
perturbation ``world_T_imu = mu exp(delta^)``, matching ``F = exp(-tau ad(u))``.

Points ``(..., 3)``, homogeneous points ``(..., 4)``, observations ``(..., 4)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visslam.core import se3, so3


@dataclass(frozen=True)
class StereoCamera:
    """A calibrated, rectified stereo rig.

    Attributes
    ----------
    K : (3, 3) left intrinsics
    baseline_m : stereo baseline (m), > 0
    imu_T_cam : (4, 4) pose of the left optical frame (x right, y down, z forward) in IMU
    """

    K: NDArray[np.float64]
    baseline_m: float
    imu_T_cam: NDArray[np.float64]

    # Derived once per camera (the filter asks several times a frame); read-only, so a caller
    # cannot change the cached value. A camera with another extrinsic is a new camera (replace).
    @cached_property
    def cam_T_imu(self) -> NDArray[np.float64]:
        """(4, 4) inverse extrinsic, IMU frame -> left camera frame (read-only)."""
        return _read_only(se3.inverse(self.imu_T_cam))

    @cached_property
    def M(self) -> NDArray[np.float64]:
        """(4, 4) stereo matrix ``[[fsu,0,cu,0],[0,fsv,cv,0],[fsu,0,cu,-fsu b],[0,fsv,cv,0]]`` (read-only)."""
        return _read_only(stereo_matrix(self.K, self.baseline_m))


def _read_only(a: NDArray) -> NDArray:
    a.setflags(write=False)
    return a


def stereo_matrix(K: ArrayLike, baseline_m: float) -> NDArray[np.float64]:
    """The course's 4x4 stereo matrix ``M`` from intrinsics (3, 3) and baseline (m)."""
    K = np.asarray(K, dtype=np.float64)
    fsu, fsv, cu, cv = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    return np.array(
        [[fsu, 0.0, cu, 0.0], [0.0, fsv, cv, 0.0], [fsu, 0.0, cu, -fsu * baseline_m], [0.0, fsv, cv, 0.0]]
    )


def pi(q: ArrayLike) -> NDArray[np.float64]:
    """Projection ``q / q[2]`` of homogeneous camera points (..., 4) -> (..., 4)."""
    q = np.asarray(q, dtype=np.float64)
    return q / q[..., 2:3]


def dpi_dq(q: ArrayLike) -> NDArray[np.float64]:
    """Jacobian of :func:`pi`: (..., 4) -> (..., 4, 4),
    ``1/q3 [[1,0,-q1/q3,0],[0,1,-q2/q3,0],[0,0,0,0],[0,0,-q4/q3,1]]``."""
    q = np.asarray(q, dtype=np.float64)
    inv3 = 1.0 / q[..., 2]
    J = np.zeros(q.shape[:-1] + (4, 4))
    J[..., 0, 0] = 1.0
    J[..., 1, 1] = 1.0
    J[..., 3, 3] = 1.0
    J[..., 0, 2] = -q[..., 0] * inv3
    J[..., 1, 2] = -q[..., 1] * inv3
    J[..., 3, 2] = -q[..., 3] * inv3
    return J * inv3[..., None, None]


def _homogeneous(m: NDArray) -> NDArray:
    return np.concatenate([m, np.ones(m.shape[:-1] + (1,))], axis=-1)


def camera_points(camera: StereoCamera, world_T_imu: ArrayLike, m_world: ArrayLike) -> NDArray[np.float64]:
    """Homogeneous camera-frame points ``q = cam_T_imu inv(world_T_imu) m`` (..., 4).

    ``world_T_imu`` (4, 4) or (..., 4, 4) broadcasts against ``m_world`` (..., 3).
    """
    m = np.asarray(m_world, dtype=np.float64)
    cam_T_world = camera.cam_T_imu @ se3.inverse(world_T_imu)
    return np.einsum("...ij,...j->...i", cam_T_world, _homogeneous(m))


def observe(camera: StereoCamera, world_T_imu: ArrayLike, m_world: ArrayLike) -> NDArray[np.float64]:
    """Predicted stereo observation ``z = M pi(q)`` of world points.

    Parameters
    ----------
    camera : StereoCamera
    world_T_imu : (4, 4) or (..., 4, 4)
    m_world : (..., 3)

    Returns
    -------
    (..., 4) ``[uL, vL, uR, vR]``; meaningless where the point is not in front (``q3 <= 0``).
    """
    q = camera_points(camera, world_T_imu, m_world)
    return np.einsum("ij,...j->...i", camera.M, pi(q))


# The type of :func:`observation_jacobians`: (camera, world_T_imu, m_world) -> (z, H_pose, H_landmark),
# a measurement model that a filter component takes as a parameter (a different one is passed in).
ObservationJacobians = Callable[["StereoCamera", ArrayLike, ArrayLike], tuple[NDArray, NDArray, NDArray]]


def observation_jacobians(
    camera: StereoCamera, world_T_imu: ArrayLike, m_world: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Predicted observation and its Jacobians for points seen from one pose.

    Parameters
    ----------
    camera : StereoCamera
    world_T_imu : (4, 4) pose mean ``mu``
    m_world : (L, 3) landmark means

    Returns
    -------
    z : (L, 4) predicted observations
    H_pose : (L, 4, 6) ``dz/d delta`` for ``world_T_imu = mu exp(delta^)``:
        ``-M dpi(q) cam_T_imu odot(inv(mu) m)``
    H_landmark : (L, 4, 3) ``dz/dm = M dpi(q) cam_T_imu inv(mu) P^T``
    """
    m = np.asarray(m_world, dtype=np.float64)
    z, H_pose, H_s = observation_jacobians_homogeneous(camera, world_T_imu, _homogeneous(m))
    return z, H_pose, H_s[..., :3]


def observation_jacobians_homogeneous(
    camera: StereoCamera, world_T_imu: ArrayLike, s_world: ArrayLike, pose_jacobian: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64]]:
    """As :func:`observation_jacobians` for homogeneous world points ``s = [w m; w]`` (any scale
    ``w``, including points at infinity, ``w = 0``): the projection is scale invariant.

    Returns
    -------
    z : (L, 4), H_pose : (L, 4, 6) (None without ``pose_jacobian``), H_s : (L, 4, 4) ``dz/ds``
    """
    s = np.asarray(s_world, dtype=np.float64)
    imu_T_world = se3.inverse(world_T_imu)
    s_imu = np.einsum("ij,...j->...i", imu_T_world, s)
    q = np.einsum("ij,...j->...i", camera.cam_T_imu, s_imu)
    MJ = camera.M @ dpi_dq(q)  # (L, 4, 4)
    z = np.einsum("ij,...j->...i", camera.M, pi(q))
    H_pose = -MJ @ camera.cam_T_imu @ se3.odot(s_imu) if pose_jacobian else None
    H_s = MJ @ (camera.cam_T_imu @ imu_T_world)
    return z, H_pose, H_s


@dataclass(frozen=True)
class Triangulation:
    """Stereo triangulation of observations.

    Attributes
    ----------
    m_cam : (..., 3) points in the left camera frame (NaN where invalid)
    J_cam : (..., 3, 4) ``d m_cam / d z`` (NaN where invalid)
    valid : (...) bool, disparity ``uL - uR`` above the threshold
    """

    m_cam: NDArray[np.float64]
    J_cam: NDArray[np.float64]
    valid: NDArray[np.bool_]


def triangulate(camera: StereoCamera, z: ArrayLike, min_disparity_px: float = 0.0) -> Triangulation:
    """Invert the stereo model: depth ``fsu b / d`` with disparity ``d = uL - uR``; the row
    is the mean of ``vL`` and ``vR`` (both are noisy copies on a rectified rig).

    Parameters
    ----------
    camera : StereoCamera
    z : (..., 4) observations ``[uL, vL, uR, vR]``
    min_disparity_px : observations with ``d <= min_disparity_px`` are invalid (never divided)

    Returns
    -------
    Triangulation
    """
    z = np.asarray(z, dtype=np.float64)
    K = camera.K
    fsu, fsv, cu, cv = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    b = camera.baseline_m
    d = z[..., 0] - z[..., 2]
    valid = np.isfinite(d) & (d > max(min_disparity_px, 0.0))
    d_safe = np.where(valid, d, 1.0)
    depth = fsu * b / d_safe
    v = 0.5 * (z[..., 1] + z[..., 3])
    x = (z[..., 0] - cu) * depth / fsu
    y = (v - cv) * depth / fsv
    m_cam = np.stack([x, y, depth], axis=-1)

    # d depth / d z = -depth / d * [1, 0, -1, 0]
    dd = -depth / d_safe
    J = np.zeros(z.shape[:-1] + (3, 4))
    J[..., 2, 0] = dd
    J[..., 2, 2] = -dd
    J[..., 0, 0] = depth / fsu + (z[..., 0] - cu) / fsu * dd
    J[..., 0, 2] = -(z[..., 0] - cu) / fsu * dd
    J[..., 1, 0] = (v - cv) / fsv * dd
    J[..., 1, 2] = -(v - cv) / fsv * dd
    J[..., 1, 1] = 0.5 * depth / fsv
    J[..., 1, 3] = 0.5 * depth / fsv
    m_cam = np.where(valid[..., None], m_cam, np.nan)
    J = np.where(valid[..., None, None], J, np.nan)
    return Triangulation(m_cam=m_cam, J_cam=J, valid=valid)


def triangulate_world(
    camera: StereoCamera, world_T_imu: ArrayLike, z: ArrayLike, min_disparity_px: float = 0.0
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Triangulate into the world frame with Jacobians for state augmentation.

    Parameters
    ----------
    camera : StereoCamera
    world_T_imu : (4, 4) pose mean ``mu``
    z : (L, 4) observations
    min_disparity_px : see :func:`triangulate`

    Returns
    -------
    m_world : (L, 3)
    G_pose : (L, 3, 6) ``dm/d delta`` for ``world_T_imu = mu exp(delta^)``:
        ``R_mu [I, -hat(m_imu)]``
    G_z : (L, 3, 4) ``dm/dz = R_mu R_ic J_cam``
    valid : (L,) bool
    """
    mu = np.asarray(world_T_imu, dtype=np.float64)
    tri = triangulate(camera, z, min_disparity_px)
    R_ic = camera.imu_T_cam[:3, :3]
    m_imu = tri.m_cam @ R_ic.T + camera.imu_T_cam[:3, 3]
    m_world = m_imu @ mu[:3, :3].T + mu[:3, 3]
    L = m_imu.shape[0]
    G_pose = np.empty((L, 3, 6))
    G_pose[:, :, :3] = mu[:3, :3]
    G_pose[:, :, 3:] = -mu[:3, :3] @ so3.hat(m_imu)
    G_z = mu[:3, :3] @ R_ic @ tri.J_cam
    return m_world, G_pose, G_z, tri.valid
