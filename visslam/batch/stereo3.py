"""The stereo measurement of the batch: three rows ``[uL, uR, v]``, as GTSAM's StereoPoint2.

A rectified rig measures the same image row twice (``vL``, ``vR``); the batch uses their
mean ``v`` (noise std ``sqrt(sigma_vL^2 + sigma_vR^2) / 2``), so each observation has three
independent rows with stds ``[sigma_uL, sigma_uR, sigma_v]``. With ``q = cam_T_world m`` (left
optical frame) the model is

    uL = fx q1 / q3 + cx,    uR = fx (q1 - b) / q3 + cx,    v = fy q2 / q3 + cy,

the course's ``M pi(q)`` with its two row entries averaged. Everything here is numpy and
batched over observations, for gating and the per-landmark refinement.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera


def measurement3(z_px: ArrayLike) -> NDArray[np.float64]:
    """``[uL, vL, uR, vR]`` (..., 4) -> ``[uL, uR, v]`` (..., 3) with ``v = (vL + vR) / 2``."""
    z = np.asarray(z_px, dtype=np.float64)
    return np.stack([z[..., 0], z[..., 2], 0.5 * (z[..., 1] + z[..., 3])], axis=-1)


def sigma3(sigma_pixel: ArrayLike) -> NDArray[np.float64]:
    """Pixel stds of ``[uL, vL, uR, vR]`` (4,) -> stds of ``[uL, uR, v]`` (3,)."""
    s = np.asarray(sigma_pixel, dtype=np.float64)
    return np.array([s[0], s[2], 0.5 * np.hypot(s[1], s[3])])


def cam_T_world(camera: StereoCamera, world_T_imu: ArrayLike) -> NDArray[np.float64]:
    """(..., 4, 4) world -> left camera transforms ``cam_T_imu inv(world_T_imu)``."""
    return camera.cam_T_imu @ se3.inverse(np.asarray(world_T_imu, dtype=np.float64))


@dataclass(frozen=True)
class Prediction:
    """Predicted measurements of points seen from cameras.

    Attributes
    ----------
    z3 : (P, 3) predicted ``[uL, uR, v]``
    depth_m : (P,) ``q3``, the depth in the left camera (<= 0: behind the camera)
    H_point : (P, 3, 3) ``d z3 / d m_world``
    """

    z3: NDArray[np.float64]
    depth_m: NDArray[np.float64]
    H_point: NDArray[np.float64]


def predict(camera: StereoCamera, cam_T_world_obs: NDArray, m_world: NDArray) -> Prediction:
    """Project world points through per-observation cameras.

    Parameters
    ----------
    camera : StereoCamera (intrinsics, baseline)
    cam_T_world_obs : (P, 4, 4) world -> left camera of each observation
    m_world : (P, 3) the observed points

    Returns
    -------
    Prediction; meaningless rows where ``depth_m <= 0``.
    """
    K, b = camera.K, camera.baseline_m
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    R = cam_T_world_obs[:, :3, :3]
    q = np.einsum("pij,pj->pi", R, m_world) + cam_T_world_obs[:, :3, 3]
    q3 = q[:, 2]
    inv = 1.0 / np.where(np.abs(q3) > 1e-12, q3, 1e-12)
    z3 = np.stack([fx * q[:, 0] * inv + cx, fx * (q[:, 0] - b) * inv + cx, fy * q[:, 1] * inv + cy], axis=1)
    dz_dq = np.zeros((q.shape[0], 3, 3))
    dz_dq[:, 0, 0] = fx * inv
    dz_dq[:, 0, 2] = -fx * q[:, 0] * inv**2
    dz_dq[:, 1, 0] = fx * inv
    dz_dq[:, 1, 2] = -fx * (q[:, 0] - b) * inv**2
    dz_dq[:, 2, 1] = fy * inv
    dz_dq[:, 2, 2] = -fy * q[:, 1] * inv**2
    return Prediction(z3=z3, depth_m=q3, H_point=dz_dq @ R)


def chi2(camera: StereoCamera, world_T_imu: NDArray, m_world: NDArray, frame: NDArray, landmark: NDArray,
         z3: NDArray, sigma: NDArray) -> NDArray[np.float64]:
    """Whitened squared residual of every observation (3 dof each; inf where the point is not
    in front of the camera or not finite).

    Parameters
    ----------
    camera : StereoCamera
    world_T_imu : (N, 4, 4) poses
    m_world : (M, 3) landmarks (NaN allowed)
    frame, landmark : (P,) indices of each observation
    z3 : (P, 3) measured ``[uL, uR, v]``
    sigma : (3,) stds of the rows

    Returns
    -------
    (P,) chi-square values
    """
    c_T_w = cam_T_world(camera, world_T_imu)
    pred = predict(camera, c_T_w[frame], m_world[landmark])
    r = (z3 - pred.z3) / sigma
    out = np.einsum("pi,pi->p", r, r)
    return np.where((pred.depth_m > 0) & np.isfinite(out), out, np.inf)
