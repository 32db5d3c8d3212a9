"""Frames whose features repeat the previous frame's pixels exactly, while the vehicle moves.

Measured on both real files (0027.npz: 91 of 1105 frame pairs, 03.npz: 153 of 1009): every
landmark seen in frames k and k+1 has identical ``uL, vL, uR, vR`` in both, so vision says "no
motion" where the IMU moves a metre. The other checks leave such pairs out
(:func:`visslam.diagnostics.twoframe.frozen_pairs`). Against 0027.npz's truth the tracks that go on
past such a pair stay one frame behind; what a filter should do about it is open (docs/doctor.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.diagnostics.twoframe import frozen_pairs
from visslam.io.dataset import Dataset

NAME = "repeated frames"


@dataclass(frozen=True)
class RepeatsReport:
    """Frame pairs (k, k+1) whose shared features have identical pixels.

    Attributes
    ----------
    verdict : "none" or "found"
    frames : (R,) int64, k of each such pair
    n_pairs : frame pairs in the file (N - 1)
    moving_m : (R,) distance the velocities integrate to over each such pair (m)
    fix : what to do, or ""
    """

    verdict: str
    frames: NDArray[np.int64]
    n_pairs: int
    moving_m: NDArray[np.float64]
    fix: str

    def describe(self) -> str:
        """One line: how many pairs, how far the vehicle moved meanwhile, the first few frames."""
        if self.verdict == "none":
            return f"{NAME}: none; no frame repeats the previous frame's features; fix: none needed"
        share = 100.0 * self.frames.size / max(self.n_pairs, 1)
        first = ", ".join(str(int(k) + 1) for k in self.frames[:8]) + (", ..." if self.frames.size > 8 else "")
        return (f"{NAME}: found; {self.frames.size} of {self.n_pairs} frame pairs ({share:.1f} %) have frame k+1's "
                f"features equal to frame k's while the velocities move {np.median(self.moving_m):.2f} m (median); "
                f"frames k+1 = {first}; fix: {self.fix}")


def diagnose(dataset: Dataset) -> RepeatsReport:
    """Find the frame pairs whose shared features repeat exactly."""
    frames = frozen_pairs(dataset)
    n_pairs = max(dataset.n_frames - 1, 0)
    moving = np.linalg.norm(dataset.linear_velocity_imu[frames], axis=1) * dataset.tau_s[frames]
    if frames.size == 0:
        return RepeatsReport("none", frames, n_pairs, moving, "")
    return RepeatsReport("found", frames, n_pairs, moving,
                         "none known (docs/doctor.md); the doctor's other checks leave them out")
