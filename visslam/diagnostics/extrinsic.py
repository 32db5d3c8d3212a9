"""Is the extrinsic rotation mirrored relative to the gyro? Decided from the data alone.

Between consecutive frames, landmarks seen in both are triangulated in each camera frame;
their rigid alignment (Kabsch, trimmed to be robust to mismatches) gives the camera
rotation, which the given ``imu_T_cam`` turns into an IMU-frame rotation. Its yaw rate is
regressed against the gyro's z rate (Theil-Sen, robust): a slope near +1 means the
extrinsic agrees with the gyro; near -1 means it is expressed in a y-right, z-down body
frame (the course's format B files), fixed by ``imu_T_cam = diag(1, -1, -1, 1) @ imu_T_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation
from scipy.stats import theilslopes

from visslam.core.stereo import triangulate
from visslam.io.dataset import Dataset

NAME = "extrinsic rotation"
FIX = "imu_T_cam = diag(1, -1, -1, 1) @ imu_T_cam"
MIN_POINTS = 8  # landmarks seen in both frames needed for a rotation estimate


@dataclass(frozen=True)
class ExtrinsicReport:
    """Verdict of the mirrored-extrinsic check.

    Attributes
    ----------
    verdict : "mirrored", "fine" or "inconclusive"
    slope : Theil-Sen slope of vision yaw rate against gyro z rate (NaN if not computable)
    slope_low, slope_high : its 95 % confidence interval
    n_pairs : frame pairs with a rotation estimate
    gyro_z_std : std of the gyro z rate over those pairs (rad/s); small = no turns to judge by
    fix : the fix to apply, or "" when none is needed
    """

    verdict: str
    slope: float
    slope_low: float
    slope_high: float
    n_pairs: int
    gyro_z_std: float
    fix: str

    def describe(self) -> str:
        """One line: the verdict, the slope with its interval, and the fix."""
        if np.isfinite(self.slope):
            slope = (f"slope of vision yaw rate vs gyro z: {self.slope:+.3f} "
                     f"(95% CI {self.slope_low:+.3f} .. {self.slope_high:+.3f}; {self.n_pairs} frame pairs, "
                     f"gyro z std {self.gyro_z_std:.3f} rad/s)")
        else:  # too little data for a regression: say why instead of printing nan
            slope = (f"slope of vision yaw rate vs gyro z: not computed ({self.n_pairs} frame pairs with a "
                     f"camera rotation, gyro z std {self.gyro_z_std:.3f} rad/s)")
        if self.verdict == "mirrored":
            fix = f"fix: {self.fix} (visslam run --fix-extrinsic flip, or auto)"
        elif self.verdict == "fine":
            fix = "fix: none needed"
        else:
            fix = "fix: cannot tell (too few turns or too few shared landmarks)"
        return f"{NAME}: {self.verdict}; {slope}; {fix}"


def kabsch_trimmed(a: NDArray[np.float64], b: NDArray[np.float64], keep: float = 0.6) -> NDArray[np.float64]:
    """Rotation R (3, 3) with ``a ~ R b + t`` for point sets (L, 3), refit on the best ``keep`` fraction.

    The first fit uses every point; the refit drops the largest residuals (mismatched or
    badly triangulated points) so a minority of outliers cannot steer the rotation.
    """
    def fit(a: NDArray, b: NDArray) -> tuple[Rotation, NDArray]:
        ca, cb = a.mean(axis=0), b.mean(axis=0)
        rot, _ = Rotation.align_vectors(a - ca, b - cb)
        return rot, ca - rot.apply(cb)

    rot, t = fit(a, b)
    res = np.linalg.norm(a - rot.apply(b) - t, axis=1)
    best = np.argsort(res)[: max(MIN_POINTS // 2 + 1, int(keep * len(res)))]
    rot, _ = fit(a[best], b[best])
    return rot.as_matrix()


def vision_rotation_steps(dataset: Dataset, pairs: NDArray[np.int64], max_depth_m: float = 60.0,
                          min_disparity_px: float = 1.0) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """IMU rotations ``imu_k R imu_k+1`` between frames k and k+1 from stereo points (trimmed
    Kabsch of the points both frames triangulate, through the given extrinsic).

    Parameters
    ----------
    pairs : (F,) frames k to try

    Returns
    -------
    frames : (E,) the k with at least MIN_POINTS shared points, in the order of ``pairs``
    R : (E, 3, 3) their rotations
    """
    cam, obs = dataset.camera, dataset.observations
    R_ic = cam.imu_T_cam[:3, :3]
    frames, steps = [], []
    for k in pairs:
        prev_lm, prev_z = obs.at_frame(k)
        lm, z = obs.at_frame(k + 1)
        common, ia, ib = np.intersect1d(prev_lm, lm, assume_unique=True, return_indices=True)
        if common.size < MIN_POINTS:
            continue
        ta, tb = triangulate(cam, prev_z[ia], min_disparity_px), triangulate(cam, z[ib], min_disparity_px)
        ok = ta.valid & tb.valid & (ta.m_cam[:, 2] < max_depth_m) & (tb.m_cam[:, 2] < max_depth_m)
        if np.count_nonzero(ok) >= MIN_POINTS:
            R_cam = kabsch_trimmed(ta.m_cam[ok], tb.m_cam[ok])  # cam_k R cam_k+1
            steps.append(R_ic @ R_cam @ R_ic.T)  # imu_k R imu_k+1 through the given extrinsic
            frames.append(k)
    return np.asarray(frames, np.int64), np.asarray(steps, float).reshape(-1, 3, 3)


def vision_yaw_rates(dataset: Dataset, max_depth_m: float = 60.0, min_disparity_px: float = 1.0,
                     max_pairs: int | None = None) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Yaw rate (rad/s, about IMU z) of the camera between frames k and k+1, from stereo points.

    ``max_pairs`` limits the work to the frame pairs with the largest gyro z rates (None: all).

    Returns
    -------
    frames : (F,) k of each estimated pair
    yaw_rate : (F,) z component of ``log(imu_k R imu_k+1) / tau_k`` using the given extrinsic
    """
    tau = dataset.tau_s
    pairs = np.arange(dataset.n_frames - 1)
    if max_pairs is not None and pairs.size > max_pairs:
        # the pairs that turn most: selecting on the regressor (gyro) leaves the slope unbiased
        # and gives it the most leverage
        turn = np.abs(dataset.angular_velocity_imu[pairs, 2])
        pairs = np.sort(pairs[np.argsort(-turn, kind="stable")[:max_pairs]])
    frames, R_imu = vision_rotation_steps(dataset, pairs[tau[pairs] > 0], max_depth_m, min_disparity_px)
    rates = Rotation.from_matrix(R_imu).as_rotvec()[:, 2] / tau[frames] if frames.size else np.zeros(0)
    return frames, rates


def diagnose(dataset: Dataset, min_pairs: int = 20, min_gyro_std: float = 0.01,
             max_pairs: int | None = 600) -> ExtrinsicReport:
    """Check whether the dataset's extrinsic is mirrored relative to its gyro.

    Parameters
    ----------
    dataset : Dataset
    min_pairs : fewest frame pairs with a rotation estimate for a verdict
    min_gyro_std : least gyro z variation (rad/s) for a verdict (straight driving tells nothing)
    max_pairs : frame pairs to use at most, those turning most (bounds the time on long files)

    Returns
    -------
    ExtrinsicReport
    """
    frames, yaw = vision_yaw_rates(dataset, max_pairs=max_pairs)
    gyro = dataset.angular_velocity_imu[frames, 2] if frames.size else np.zeros(0)
    gyro_std = float(np.std(gyro)) if gyro.size else 0.0
    if frames.size < min_pairs or gyro_std < min_gyro_std:
        return ExtrinsicReport("inconclusive", float("nan"), float("nan"), float("nan"), int(frames.size), gyro_std, "")
    slope, _, low, high = theilslopes(yaw, gyro, alpha=0.95)
    if slope < -0.5 and high < 0:
        verdict, fix = "mirrored", FIX
    elif slope > 0.5 and low > 0:
        verdict, fix = "fine", ""
    else:
        verdict, fix = "inconclusive", ""
    return ExtrinsicReport(verdict, float(slope), float(low), float(high), int(frames.size), gyro_std, fix)
