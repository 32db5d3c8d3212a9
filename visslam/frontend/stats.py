"""Statistics of a course-format features array: any file's, real, generated or tracked.

Pure functions of the observations; :func:`feature_stats` takes the dense ``(4, M, N)`` array
(``-1`` where unobserved) or sparse :class:`~visslam.io.dataset.Observations`, so real files,
generated ones and ``visslam track`` output can be set side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.io.dataset import Observations


@dataclass(frozen=True)
class FeatureStats:
    """Distributions of a features array and their summaries.

    Attributes
    ----------
    per_frame : (N,) observations in each frame
    track_length : (M,) frames each column is observed in (columns never observed: 0)
    disparity_px : (P,) ``uL - uR`` of every observation
    row_diff_px : (P,) ``|vL - vR|`` of every observation
    first_frame : (M,) frame of each column's first observation (-1 if never observed)
    first_z_px : (M, 4) that observation ``[uL, vL, uR, vR]`` (the detection, for a front end)
    """

    per_frame: NDArray[np.int64]
    track_length: NDArray[np.int64]
    disparity_px: NDArray[np.float64]
    row_diff_px: NDArray[np.float64]
    first_frame: NDArray[np.int64]
    first_z_px: NDArray[np.float64]

    @property
    def n_frames(self) -> int:
        return int(self.per_frame.shape[0])

    @property
    def n_columns(self) -> int:
        return int(self.track_length.shape[0])

    @property
    def n_observations(self) -> int:
        return int(self.disparity_px.shape[0])

    @property
    def per_frame_mean(self) -> float:
        return float(np.mean(self.per_frame)) if self.per_frame.size else 0.0

    @property
    def per_frame_min(self) -> int:
        return int(np.min(self.per_frame)) if self.per_frame.size else 0

    @property
    def per_frame_max(self) -> int:
        return int(np.max(self.per_frame)) if self.per_frame.size else 0

    def _observed_lengths(self) -> NDArray[np.int64]:
        return self.track_length[self.track_length > 0]

    @property
    def length_mean(self) -> float:
        t = self._observed_lengths()
        return float(np.mean(t)) if t.size else 0.0

    @property
    def length_median(self) -> float:
        t = self._observed_lengths()
        return float(np.median(t)) if t.size else 0.0

    @property
    def length_min(self) -> int:
        t = self._observed_lengths()
        return int(np.min(t)) if t.size else 0

    @property
    def length_max(self) -> int:
        t = self._observed_lengths()
        return int(np.max(t)) if t.size else 0

    @property
    def disparity_median_px(self) -> float:
        return float(np.median(self.disparity_px)) if self.disparity_px.size else float("nan")

    @property
    def nonpositive_disparity_fraction(self) -> float:
        return float(np.mean(self.disparity_px <= 0)) if self.disparity_px.size else 0.0

    @property
    def row_diff_median_px(self) -> float:
        return float(np.median(self.row_diff_px)) if self.row_diff_px.size else float("nan")

    @property
    def row_diff_max_px(self) -> float:
        return float(np.max(self.row_diff_px)) if self.row_diff_px.size else float("nan")

    def summary(self) -> dict[str, float]:
        """The scalars of a comparison table, by name."""
        return {
            "frames": self.n_frames, "columns": self.n_columns, "observations": self.n_observations,
            "per_frame_mean": self.per_frame_mean, "per_frame_min": self.per_frame_min,
            "per_frame_max": self.per_frame_max, "length_mean": self.length_mean,
            "length_median": self.length_median, "length_max": self.length_max,
            "disparity_median_px": self.disparity_median_px,
            "nonpositive_disparity_fraction": self.nonpositive_disparity_fraction,
            "row_diff_median_px": self.row_diff_median_px, "row_diff_max_px": self.row_diff_max_px,
        }


def feature_stats(features: Observations | NDArray[np.float64]) -> FeatureStats:
    """Observations per frame, track lengths, disparities and row differences.

    Parameters
    ----------
    features : Observations, or the course's dense (4, M, N) float array with ``-1`` in all
        four rows where landmark ``j`` is not observed at frame ``k``

    Returns
    -------
    FeatureStats
    """
    if isinstance(features, Observations):
        obs = features
    else:
        a = np.asarray(features, dtype=np.float64)
        if a.ndim != 3 or a.shape[0] != 4:
            raise ValueError(f"features must have shape (4, M, N), got {a.shape}")
        obs = Observations.from_dense(a)
    z = obs.z_px
    first, z0 = first_observations(obs)
    return FeatureStats(per_frame=obs.per_frame_counts(), track_length=obs.track_lengths(),
                        disparity_px=z[:, 0] - z[:, 2], row_diff_px=np.abs(z[:, 1] - z[:, 3]),
                        first_frame=first, first_z_px=z0)


def first_observations(obs: Observations) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(M,) first frame and (M, 4) first observation of every column (columns never observed:
    frame -1, zeros)."""
    M = obs.n_landmarks
    first = np.full(M, -1, np.int64)
    z = np.zeros((M, 4))
    # observations are sorted by frame: in a reversed pass the last write is the earliest
    first[obs.landmark[::-1]] = obs.frame[::-1]
    z[obs.landmark[::-1]] = obs.z_px[::-1]
    return first, z
