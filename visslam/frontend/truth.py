"""Ground truth for front-end tracks from rendered depth maps (``depth/NNNNNN.npz``).

A track's true landmark is the surface point under its first detection: the left pixel
``(uL, vL)`` of its first frame back-projected at the rendered depth of that pixel (the corner
sits on a pixel centre, where the renderer sampled the depth), moved to the world by the true
pose. An observation is flagged as an outlier (a mismatch: the track slid onto another surface,
or the right match is wrong) when the true landmark projects more than ``outlier_px`` away from
it in any of ``uL, vL, uR, vR``. A track whose first pixel has no surface (depth 0) has no true
landmark: its landmark is the stereo triangulation of its first observation and all its
observations are flagged.

Limits: a corner on an occluding edge takes whichever side its pixel centre hits, so a track
that follows the other side is flagged as a mismatch from the start.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from visslam.core import stereo
from visslam.core.stereo import StereoCamera
from visslam.frontend.output import TrackedTruth
from visslam.frontend.stats import first_observations
from visslam.io.dataset import Observations

DEFAULT_OUTLIER_PX = 3.0  # about 10 sigma of LK's error on textured images; mismatches are far beyond


def depth_at_first(obs: Observations, depth_of_frame: Callable[[int], NDArray[np.float32]]) -> NDArray[np.float64]:
    """(M,) rendered depth (m, 0 = no surface) under each column's first left pixel.

    ``depth_of_frame(k)`` returns the (H, W) depth map of output frame ``k``; it is called once
    per frame in which a track starts.
    """
    first, z = first_observations(obs)
    out = np.zeros(obs.n_landmarks)
    for k in np.unique(first[first >= 0]):
        j = np.flatnonzero(first == k)
        d = depth_of_frame(int(k))
        H, W = d.shape
        col = np.clip(np.rint(z[j, 0]).astype(np.int64), 0, W - 1)
        row = np.clip(np.rint(z[j, 1]).astype(np.int64), 0, H - 1)
        out[j] = d[row, col]
    return out


def tracked_truth(obs: Observations, depth_m: NDArray[np.float64], world_T_imu: NDArray[np.float64],
                  camera: StereoCamera, outlier_px: float = DEFAULT_OUTLIER_PX) -> TrackedTruth:
    """True landmarks, outlier flags and the inliers' pixel error spread of front-end tracks.

    Parameters
    ----------
    obs : the tracks' observations (N frames, M columns)
    depth_m : (M,) depth under each column's first left pixel (:func:`depth_at_first`)
    world_T_imu : (N, 4, 4) true poses of the tracked frames
    camera : StereoCamera the images were rendered with
    outlier_px : largest error of an inlier in any channel

    Returns
    -------
    TrackedTruth; ``sigma_pixel`` is 1.4826 times the median absolute error per channel over the
    inliers that are not a first observation (whose uL, vL are exact by construction), None
    when there are none.
    """
    first, z0 = first_observations(obs)
    M = obs.n_landmarks
    K = camera.K
    has_surface = depth_m > 0
    m_cam = np.stack([(z0[:, 0] - K[0, 2]) / K[0, 0] * depth_m, (z0[:, 1] - K[1, 2]) / K[1, 1] * depth_m,
                      depth_m], axis=1)
    if np.any(~has_surface):  # no surface under the pixel: the stereo point stands in (flagged below)
        tri = stereo.triangulate(camera, z0[~has_surface])
        m_cam[~has_surface] = np.where(tri.valid[:, None], tri.m_cam, [[0.0, 0.0, 1.0]])
    T_first = world_T_imu[np.maximum(first, 0)]  # (M, 4, 4)
    world_T_cam = T_first @ camera.imu_T_cam
    m_world = np.einsum("mij,mj->mi", world_T_cam[:, :3, :3], m_cam) + world_T_cam[:, :3, 3]
    if M == 0:
        return TrackedTruth(np.zeros((0, 3)), np.zeros(0, bool), None)
    predicted = stereo.observe(camera, world_T_imu[obs.frame], m_world[obs.landmark])
    err = obs.z_px - predicted
    q = stereo.camera_points(camera, world_T_imu[obs.frame], m_world[obs.landmark])
    outlier = ~has_surface[obs.landmark] | (q[:, 2] <= 0) | np.any(~(np.abs(err) <= outlier_px), axis=1)
    later = obs.frame != first[obs.landmark]
    use = ~outlier & later
    sigma = 1.4826 * np.median(np.abs(err[use]), axis=0) if use.any() else None
    return TrackedTruth(m_world=m_world, outlier=outlier, sigma_pixel=sigma)
