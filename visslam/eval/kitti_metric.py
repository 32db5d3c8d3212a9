"""The KITTI odometry benchmark's error (``devkit_odometry``, ``cpp/evaluate_odometry.cpp``).

Definition of the devkit, vectorized:

- path distances along the *ground truth*: ``dist[0] = 0``, ``dist[i] = dist[i-1] + |t_i - t_(i-1)|``
  (``trajectoryDistances``);
- subsequences start at every 10th frame (``step_size = 10``) and have the lengths 100, 200,
  ..., 800 m; the last frame of one is the first frame ``i`` with ``dist[i] > dist[first] + len``
  (``lastFrameFromSegmentLength``; none: the subsequence is left out);
- per subsequence ``E = inv(inv(est_first) est_last) (inv(gt_first) gt_last)``
  (``pose_error = inv(pose_delta_result) * pose_delta_gt``), translation error ``|t(E)| / len``
  and rotation error ``acos(clamp((trace(R(E)) - 1) / 2, -1, 1)) / len``;
- the sequence's figures are the plain means over all subsequences (``saveStats``), reported as
  % (``100 t``) and, here, deg per 100 m (``100 * 180/pi * r``).

Unlike the devkit (single-precision distances and errors) everything is in double precision.
The errors are of relative poses, so they do not depend on either trajectory's world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError

KITTI_LENGTHS_M: tuple[float, ...] = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
KITTI_STEP_FRAMES = 10


@dataclass(frozen=True)
class KittiOdometryError:
    """The KITTI odometry error of one sequence (see :func:`kitti_odometry_error`).

    Attributes
    ----------
    first_frame, last_frame : (S,) int64 frames of each subsequence, in the devkit's order
        (first frame, then length)
    length_m : (S,) its nominal length
    translation_error : (S,) ``|t(E)| / len`` (m per m)
    rotation_error_rad_per_m : (S,) ``angle(R(E)) / len``
    translation_percent : mean translation error x 100 (NaN without subsequences)
    rotation_deg_per_100m : mean rotation error in deg per 100 m (NaN without subsequences)
    """

    first_frame: NDArray[np.int64]
    last_frame: NDArray[np.int64]
    length_m: NDArray[np.float64]
    translation_error: NDArray[np.float64]
    rotation_error_rad_per_m: NDArray[np.float64]
    translation_percent: float
    rotation_deg_per_100m: float

    @property
    def n_subsequences(self) -> int:
        return int(self.first_frame.size)


def trajectory_distances(world_T_body: NDArray) -> NDArray[np.float64]:
    """Distance along the positions from the first pose (the devkit's ``trajectoryDistances``).

    Parameters
    ----------
    world_T_body : (N, 4, 4)

    Returns
    -------
    (N,) metres, ``dist[0] = 0``
    """
    p = np.asarray(world_T_body, dtype=np.float64)[:, :3, 3]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(step)])


def last_frames(dist_m: NDArray, first_frames: NDArray, length_m: float) -> NDArray[np.int64]:
    """The devkit's ``lastFrameFromSegmentLength`` for many first frames: the first frame ``i``
    with ``dist[i] > dist[first] + length``, or -1.

    Parameters
    ----------
    dist_m : (N,) non-decreasing distances
    first_frames : (F,) int
    length_m : subsequence length

    Returns
    -------
    (F,) int64
    """
    d = np.asarray(dist_m, dtype=np.float64)
    first = np.asarray(first_frames, dtype=np.int64)
    i = np.searchsorted(d, d[first] + length_m, side="right")  # first index with d > target (>= first)
    return np.where(i < d.size, i, -1).astype(np.int64)


def kitti_odometry_error(est_world_T_body: NDArray, gt_world_T_body: NDArray, *,
                         lengths_m: tuple[float, ...] = KITTI_LENGTHS_M,
                         step_frames: int = KITTI_STEP_FRAMES) -> KittiOdometryError:
    """The KITTI odometry translational (%) and rotational (deg/100 m) error of one sequence.

    The definition of the KITTI devkit's ``evaluate_odometry.cpp`` (``calcSequenceErrors`` and
    ``saveStats``), see the module docstring: subsequences of 100, 200, ..., 800 m of
    ground-truth path starting every 10 frames, error ``inv(pose_delta_result) pose_delta_gt``
    divided by the length, averaged over all subsequences.

    Parameters
    ----------
    est_world_T_body, gt_world_T_body : (N, 4, 4) poses of the same frames (any world frames)
    lengths_m : subsequence lengths (m)
    step_frames : frames between subsequence starts

    Returns
    -------
    KittiOdometryError; with no subsequence long enough (a path under 100 m) the means are NaN.
    """
    est = np.asarray(est_world_T_body, dtype=np.float64)
    gt = np.asarray(gt_world_T_body, dtype=np.float64)
    if est.shape != gt.shape or est.ndim != 3 or est.shape[1:] != (4, 4):
        raise ConfigError(f"KITTI odometry error needs two (N, 4, 4) pose arrays of one length, got {est.shape} "
                          f"and {gt.shape}")
    if step_frames < 1 or not lengths_m or min(lengths_m) <= 0:
        raise ConfigError("KITTI odometry error needs step_frames >= 1 and lengths > 0")
    dist = trajectory_distances(gt)
    starts = np.arange(0, gt.shape[0], step_frames, dtype=np.int64)
    L = np.asarray(lengths_m, dtype=np.float64)
    last = np.stack([last_frames(dist, starts, float(x)) for x in L], axis=1)  # (F, len): devkit order
    first = np.broadcast_to(starts[:, None], last.shape)
    length = np.broadcast_to(L[None, :], last.shape)
    keep = last >= 0
    i, j, length = first[keep], last[keep], length[keep]
    # general inverses, as the devkit's Matrix::inv (poses read from text are not exactly rigid)
    delta_gt = np.linalg.inv(gt[i]) @ gt[j]
    delta_est = np.linalg.inv(est[i]) @ est[j]
    E = np.linalg.inv(delta_est) @ delta_gt  # pose_error = inv(pose_delta_result) * pose_delta_gt
    t_err = np.linalg.norm(E[:, :3, 3], axis=1)
    c = 0.5 * (np.trace(E[:, :3, :3], axis1=1, axis2=2) - 1.0)
    r_err = np.arccos(np.clip(c, -1.0, 1.0))
    t_rel, r_rel = t_err / length, r_err / length
    nan = float("nan")
    return KittiOdometryError(
        i.astype(np.int64), j.astype(np.int64), length.astype(np.float64), t_rel, r_rel,
        float(100.0 * np.mean(t_rel)) if t_rel.size else nan,
        float(100.0 * np.degrees(np.mean(r_rel))) if r_rel.size else nan)
