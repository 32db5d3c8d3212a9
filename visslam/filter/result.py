"""What a filter run produces, independent of the mode that produced it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

# Modes of ``visslam run``.
MODES = ("predict", "mapping", "slam")
# The batch reference of ``visslam smooth`` (not a filter, but written and evaluated alike).
BATCH_MODE = "batch"
# Every mode a results file may carry.
RESULT_MODES = MODES + (BATCH_MODE,)


@dataclass(frozen=True)
class FilterResult:
    """Estimates and bookkeeping of one filter run over a dataset of N frames, M landmarks.

    Attributes
    ----------
    mode : "predict", "mapping", "slam" (``visslam run``) or "batch" (``visslam smooth``)
    timestamps_s : (N,) frame times
    world_T_imu : (N, 4, 4) pose means after processing frame k
    pose_covariance : (N, 6, 6) covariance of the right-perturbation error
        ``xi = log(mu^-1 T_true)`` (twist order ``[v; w]``); zeros when poses were held fixed
    m_world : (M, 3) final landmark means, NaN where never initialized
    landmark_covariance : (M, 3, 3) final marginal covariances, NaN where never initialized
    landmark_initialized : (M,) bool
    n_updates, n_rejected, n_skipped, n_initialized : (N,) int per-frame counts of
        observations used as updates, rejected by the gate, skipped (e.g. disparity too
        small), used to initialize a landmark
    nis : (Q,) normalized innovation squared of each accepted update (4 dof each),
        computed before the gate with the full predicted innovation covariance
    nis_frame : (Q,) frame of each ``nis`` entry
    nis_landmark : (Q,) landmark of each ``nis`` entry
    frame_time_s : (N,) wall time spent on each frame
    wall_time_s : total wall time of the run
    landmark_chart_coordinates : (M, 3) or None, SLAM landmarks in their chart
        (``info["landmark_chart"]``), with landmark_chart_covariance (M, 3, 3), the covariance of
        ``theta(m_true) - theta``, and landmark_anchors (M, 4, 4) (NaN for charts without)
    landmark_init_frame : (M,) int or None, the frame whose observation initialized each
        landmark (-1: never), so an evaluation can tell landmarks born of a flagged outlier
    n_split : (N,) int or None, observations of frame k that failed the gate and, by the track
        policy, started a new landmark of their column (counted in ``n_initialized`` when they
        could be triangulated, else in ``n_skipped``; so a gate failure is ``n_rejected + n_split``);
        None for runs without a track policy
    imu_T_cam : (4, 4) or None, the left camera's pose in the IMU frame that the run used (after
        any extrinsic fix it applied), so an evaluation can compare camera poses; None in older files
    info : free-form metadata (noise used, fix applied, options); str -> str
    """

    mode: str
    timestamps_s: NDArray[np.float64]
    world_T_imu: NDArray[np.float64]
    pose_covariance: NDArray[np.float64]
    m_world: NDArray[np.float64]
    landmark_covariance: NDArray[np.float64]
    landmark_initialized: NDArray[np.bool_]
    n_updates: NDArray[np.int64]
    n_rejected: NDArray[np.int64]
    n_skipped: NDArray[np.int64]
    n_initialized: NDArray[np.int64]
    nis: NDArray[np.float64]
    nis_frame: NDArray[np.int64]
    nis_landmark: NDArray[np.int64]
    frame_time_s: NDArray[np.float64]
    wall_time_s: float
    info: dict[str, str] = field(default_factory=dict)
    landmark_chart_coordinates: NDArray[np.float64] | None = None
    landmark_chart_covariance: NDArray[np.float64] | None = None
    landmark_anchors: NDArray[np.float64] | None = None
    landmark_init_frame: NDArray[np.int64] | None = None
    imu_T_cam: NDArray[np.float64] | None = None
    n_split: NDArray[np.int64] | None = None

    @property
    def n_frames(self) -> int:
        return int(self.timestamps_s.shape[0])

    @property
    def positions_xyz(self) -> NDArray[np.float64]:
        """(N, 3) estimated IMU positions in the world frame."""
        return self.world_T_imu[:, :3, 3]
