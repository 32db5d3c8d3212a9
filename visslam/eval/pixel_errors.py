"""Pixel errors of a file's stereo observations against its ground truth.

For every observation ``z = [uL, vL, uR, vR]`` of column ``j`` at frame ``k`` the error is
``z - M pi(cam_T_imu inv(world_T_imu[k]) m_j)`` with the true pose and the true landmark. For a
generated file that is the simulated pixel noise (and its outliers); for a file made by
``visslam track`` on rendered images, whose true landmarks come from the depth maps at each
track's first detection, it is what the front end gets wrong. A file that stores its noise-free
pixels (``gt_features`` / ``gt_obs_features``, written with simgen's ``[track_errors]``) is
judged against those directly: ``z - z_true``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from visslam.core import stereo
from visslam.io.dataset import Dataset

CHANNELS = ("uL", "vL", "uR", "vR")
MISMATCH_PX = 3.0  # an observation farther than this from its true pixel in any channel is a mismatch
_MAD_TO_SIGMA = 1.4826  # a Gaussian's sigma from its median absolute deviation


@dataclass(frozen=True)
class PixelErrors:
    """Per-observation errors against the truth.

    Attributes
    ----------
    error_px : (P, 4) observed minus true pixel, rows of the dataset's observations
    age : (P,) frames since the column's first observation (0 at the first)
    in_front : (P,) the true landmark is in front of the camera (elsewhere the error is NaN)
    extrinsic : "as stored" or "flipped" (the mirrored course extrinsic, see FORMAT.md), or
        "stored pixels" when the file's noise-free pixels were used
    """

    error_px: NDArray[np.float64]
    age: NDArray[np.int64]
    in_front: NDArray[np.bool_]
    extrinsic: str

    def mismatch(self) -> NDArray[np.bool_]:
        """(P,) an error beyond :data:`MISMATCH_PX` in any channel (or no true pixel at all)."""
        e = np.abs(self.error_px)
        return ~self.in_front | np.any(e > MISMATCH_PX, axis=1)

    def mismatch_rate_at(self, age: int) -> float:
        """Share of mismatches among the observations made ``age`` frames after their track began
        (how a tracker's error grows with the age of its tracks); NaN when there are none."""
        at = self.age == age
        return float(np.mean(self.mismatch()[at])) if np.any(at) else float("nan")

    def summary(self) -> dict[str, float]:
        """Median (bias), robust sigma, standard deviation and 99th percentile of |error| per
        channel over the inliers, and the mismatch rate.

        A track's first observation is left out: for tracks made from images its true landmark
        is defined by that observation (the depth under its left pixel), so its left error is 0
        by construction; for generated files leaving it out changes nothing but the count."""
        later = self.age > 0
        bad = self.mismatch()[later]
        inl = self.error_px[later][~bad]
        out: dict[str, float] = {"observations": float(np.sum(later)),
                                 "mismatch_rate": float(np.mean(bad)) if bad.size else float("nan")}
        for c, name in enumerate(CHANNELS):
            e = inl[:, c]
            out[f"{name}_median_px"] = float(np.median(e)) if e.size else float("nan")
            out[f"{name}_robust_sigma_px"] = robust_sigma(e)
            out[f"{name}_std_px"] = float(np.std(e)) if e.size else float("nan")
            out[f"{name}_p99_px"] = float(np.percentile(np.abs(e), 99)) if e.size else float("nan")
        return out


def robust_sigma(e: NDArray[np.float64]) -> float:
    """``1.4826 * median(|e - median(e)|)``: a Gaussian's sigma, blind to a tail of mismatches."""
    e = np.asarray(e, dtype=np.float64)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return float("nan")
    return float(_MAD_TO_SIGMA * np.median(np.abs(e - np.median(e))))


def observation_ages(frame: NDArray[np.int64], landmark: NDArray[np.int64], n_landmarks: int) -> NDArray[np.int64]:
    """(P,) frames since each observation's column was first observed."""
    first = np.full(n_landmarks, np.iinfo(np.int64).max)
    np.minimum.at(first, landmark, frame)
    return frame - first[landmark]


def pixel_errors(dataset: Dataset) -> PixelErrors | None:
    """Errors of ``dataset``'s observations against its ground truth; None without ground truth.

    The generator stores the course's mirrored extrinsic in some presets (FORMAT.md); the
    extrinsic, as stored or flipped, whose projections lie closer to the observations is used,
    or the truth's own (``gt_imu_T_cam``) when the file records that the stored one differs.
    """
    gt = dataset.ground_truth
    if gt is None:
        return None
    obs = dataset.observations
    age = observation_ages(obs.frame, obs.landmark, obs.n_landmarks)
    if gt.z_px is not None:  # every error known exactly, whatever the stored extrinsic
        return PixelErrors(error_px=obs.z_px - gt.z_px, age=age, in_front=np.ones(len(obs), dtype=bool),
                           extrinsic="stored pixels")
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    best: PixelErrors | None = None
    candidates = (("as stored", dataset.camera.imu_T_cam), ("flipped", flip @ dataset.camera.imu_T_cam))
    if gt.imu_T_cam is not None:  # a stored-extrinsic quirk: the observations come from the true rig
        candidates = (("true (gt_imu_T_cam)", gt.imu_T_cam),)
    for name, imu_T_cam in candidates:
        camera = replace(dataset.camera, imu_T_cam=imu_T_cam)
        q = stereo.camera_points(camera, gt.world_T_imu[obs.frame], gt.m_world[obs.landmark])
        in_front = q[:, 2] > 1e-9
        z_true = np.full((len(obs), 4), np.nan)
        z_true[in_front] = stereo.observe(camera, gt.world_T_imu[obs.frame[in_front]],
                                          gt.m_world[obs.landmark[in_front]])
        e = PixelErrors(error_px=obs.z_px - z_true, age=age, in_front=in_front, extrinsic=name)
        if best is None or _median_abs(e) < _median_abs(best):
            best = e
    return best


def _median_abs(e: PixelErrors) -> float:
    a = np.abs(e.error_px[e.in_front])
    return float(np.median(a)) if a.size else float("inf")
