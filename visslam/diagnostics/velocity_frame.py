"""Are the file's linear velocities in the body frame or in the level (heading-only) frame?
Decided from the data alone.

A ground vehicle moves along its nose: its body-frame velocity has ``v_z ~ 0`` whatever the
pitch, while the same motion in the level frame (KITTI's OXTS ``vf, vl, vu``) climbs with the
pitch, ``v_up / |v| = sin(climb) = R[2, 0]`` (the z component of the body x axis in a level
world). So the check regresses the file's ``v_z / |v|`` on the pitch sine ``R[2, 0]``: slope 1
means level, 0 means body.

The pitch comes from two independent dead-reckoned attitudes, both started level at frame 0
(the world of a real file is its first IMU frame): the gyro's, and vision's (the camera
rotation between consecutive frames from stereo points, trimmed Kabsch, through the given
``imu_T_cam``; a mirrored extrinsic must be fixed first). Both drift, so the regression is
taken within windows of ``window_s`` seconds (each window's mean removed, which takes out the
slowly growing drift and the unknown initial tilt), and, because a drifting regressor
attenuates an ordinary slope towards 0 (towards "body"), as an instrumental-variables estimate:
``slope = sum(a (g + c) / 2) / sum(g c)`` with g, c the gyro and vision pitch sines, whose
errors are independent, so the slope is 1 (level) or 0 (body) however noisy either is. Its
99 % interval is cluster-robust over windows (Student t with windows - 1 degrees of freedom).
The verdict needs the two attitudes to agree on the pitch changes: their within-window
covariance (the pitch signal they share) positive at 99 % over the windows, and their
correlation at least ``min_agreement``. On a flat drive they do not agree (each is mostly its
own drift) and the check says it cannot tell; it says "level" only when the file's vertical
velocity follows a pitch that both attitudes see.

Scope: a ground vehicle (the course's KITTI drives); on an aircraft, whose body velocity is
not along its nose, the answer is meaningless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.special import stdtrit  # Student t quantiles without importing scipy.stats

from visslam.core import so3
from visslam.diagnostics.extrinsic import vision_rotation_steps
from visslam.io.dataset import Dataset

CONFIDENCE = 0.99  # of the slope's interval and of the shared pitch signal's test
MIN_SPEED_MPS = 2.0  # v_z / |v| is meaningless when (nearly) stopped
FIX_LEVEL = "visslam run --velocity-frame level (or auto)"


@dataclass(frozen=True)
class VelocityFrameReport:
    """Verdict of the velocity-frame check.

    Attributes
    ----------
    verdict : "body", "level" or "inconclusive"
    slope : instrumental-variables slope of ``v_z / |v|`` on the pitch sine (1 level, 0 body;
        NaN if not computable)
    slope_low, slope_high : its 99 % interval (cluster-robust over windows, Student t)
    agreement : within-window correlation of the gyro's and vision's pitch sines
    pitch_spread_deg : within-window pitch variation both agree on (deg; sqrt of their covariance)
    n_windows : windows used
    reason : why the verdict is inconclusive ("" otherwise)
    fix : what to run, "" when nothing is needed
    """

    verdict: str
    slope: float
    slope_low: float
    slope_high: float
    agreement: float
    pitch_spread_deg: float
    n_windows: int
    reason: str
    fix: str

    def evidence(self) -> str:
        """The numbers behind the verdict (and why it is inconclusive, when it is)."""
        if not np.isfinite(self.slope):
            return self.reason
        return (f"slope of v_z/|v| on the pitch {self.slope:+.2f}, 99% CI {self.slope_low:+.2f}..{self.slope_high:+.2f}"
                f" (1 level, 0 body); gyro/vision pitch agreement {self.agreement:.2f}, spread "
                f"{self.pitch_spread_deg:.2f} deg, {self.n_windows} windows" + (f": {self.reason}" if self.reason else ""))

    def summary(self) -> str:
        """The verdict and its evidence, for a run's info."""
        return f"{self.verdict}, {self.evidence()}"

    def describe(self) -> str:
        """One line: ``velocity frame: <verdict> (...); fix: ...``."""
        fix = {"level": f"fix: {FIX_LEVEL}",
               "body": "fix: none needed (the course's body-frame convention)"}.get(
            self.verdict, "fix: cannot tell; auto runs body (the files' documented convention), "
                          "--velocity-frame level if they are KITTI OXTS vf/vl/vu")
        return f"velocity frame: {self.verdict} ({self.evidence()}); {fix}"


def gyro_attitude(dataset: Dataset) -> NDArray[np.float64]:
    """(N, 3, 3) rotations dead-reckoned from the gyro, ``R[k+1] = R[k] exp(tau_k w_k)``, R[0] = I."""
    return _integrate(so3.exp(dataset.tau_s[:-1, None] * dataset.angular_velocity_imu[:-1]))


def vision_steps(dataset: Dataset, max_depth_m: float = 60.0,
                 min_disparity_px: float = 1.0) -> NDArray[np.float64]:
    """(N - 1, 3, 3) IMU rotations ``imu_k R imu_k+1`` from stereo points of consecutive frames
    (trimmed Kabsch through the given extrinsic); NaN where too few points are shared."""
    steps = np.full((max(dataset.n_frames - 1, 0), 3, 3), np.nan)
    frames, R = vision_rotation_steps(dataset, np.arange(dataset.n_frames - 1), max_depth_m, min_disparity_px)
    steps[frames] = R
    return steps


def _integrate(steps: NDArray) -> NDArray[np.float64]:
    R = np.empty((steps.shape[0] + 1, 3, 3))
    R[0] = np.eye(3)
    for k in range(steps.shape[0]):
        R[k + 1] = R[k] @ steps[k]
    return R


def diagnose(dataset: Dataset, window_s: float = 5.0, min_windows: int = 3, min_agreement: float = 0.5,
             min_vision_share: float = 0.9) -> VelocityFrameReport:
    """Check whether the dataset's linear velocities are in the body or the level frame.

    Parameters
    ----------
    dataset : Dataset (a mirrored extrinsic fixed: vision's pitch goes through it)
    window_s : length of the windows whose means are removed (drift and initial tilt), seconds (5 s:
        the most verdicts, none wrong, on simgen's hilly drives; docs/consistency.md)
    min_windows : fewest usable windows for a verdict
    min_agreement : least within-window correlation of the gyro's and vision's pitch
    min_vision_share : a window is used when vision gives a rotation for at least this share
        of its frame pairs (the gyro fills the others)

    Returns
    -------
    VelocityFrameReport
    """
    N = dataset.n_frames
    if N < 3:
        return _inconclusive(0, f"{N} frames")
    gyro_steps = so3.exp(dataset.tau_s[:-1, None] * dataset.angular_velocity_imu[:-1])
    vis = vision_steps(dataset)
    have = ~np.any(np.isnan(vis), axis=(1, 2))
    g = _integrate(gyro_steps)[:, 2, 0]
    c = _integrate(np.where(have[:, None, None], vis, gyro_steps))[:, 2, 0]
    v = dataset.linear_velocity_imu
    speed = np.linalg.norm(v, axis=1)
    moving = speed > MIN_SPEED_MPS
    a = np.where(moving, v[:, 2] / np.where(moving, speed, 1.0), 0.0)

    t = dataset.timestamps_s - dataset.timestamps_s[0]
    window = np.floor(t / window_s).astype(np.int64)
    rows = []  # per window: sum a h, sum g c, sum g^2, sum c^2, samples
    for w in np.unique(window):
        idx = np.flatnonzero((window == w) & moving)
        pairs = idx[idx < N - 1]
        if idx.size < 10 or pairs.size == 0 or np.mean(have[pairs]) < min_vision_share:
            continue
        A, G, Cv = (x[idx] - x[idx].mean() for x in (a, g, c))
        rows.append((A @ (0.5 * (G + Cv)), G @ Cv, G @ G, Cv @ Cv, idx.size))
    if len(rows) < min_windows:
        return _inconclusive(len(rows), f"{len(rows)} usable windows of {window_s:g} s (moving, with vision)")
    S = np.array(rows)
    n_w = S.shape[0]
    num, den = S[:, 0].sum(), S[:, 1].sum()
    agreement = float(den / np.sqrt(S[:, 2].sum() * S[:, 3].sum())) if S[:, 2].sum() * S[:, 3].sum() > 0 else 0.0
    spread = float(np.degrees(np.sqrt(max(den, 0.0) / S[:, 4].sum())))
    t_shared = den / max(np.std(S[:, 1], ddof=1) * np.sqrt(n_w), 1e-300)  # t statistic of the shared signal
    if not (agreement >= min_agreement and t_shared > stdtrit(n_w - 1, CONFIDENCE)):
        return VelocityFrameReport("inconclusive", float("nan"), float("nan"), float("nan"), agreement, spread,
                                   n_w, f"gyro and vision do not agree on the pitch (agreement {agreement:.2f}, "
                                   f"spread {spread:.2f} deg over {n_w} windows): too flat or too noisy to tell", "")
    slope = num / den
    se = float(np.sqrt(np.sum((S[:, 0] - slope * S[:, 1]) ** 2) * n_w / (n_w - 1)) / abs(den))  # by window
    q = float(stdtrit(n_w - 1, 0.5 + CONFIDENCE / 2))
    lo, hi = slope - q * se, slope + q * se
    if 0.5 <= lo and hi <= 1.5:
        verdict, reason, fix = "level", "", FIX_LEVEL
    elif -0.5 <= lo and hi <= 0.5:
        verdict, reason, fix = "body", "", ""
    else:
        verdict, reason, fix = "inconclusive", "the interval does not single out 0 (body) or 1 (level)", ""
    return VelocityFrameReport(verdict, float(slope), float(lo), float(hi), agreement, spread, len(rows), reason, fix)


def _inconclusive(n_windows: int, why: str) -> VelocityFrameReport:
    nan = float("nan")
    return VelocityFrameReport("inconclusive", nan, nan, nan, nan, nan, n_windows, f"too little data ({why})", "")
