"""Trajectory and map error metrics: ATE, RPE (distance and frame segments), landmark error.

Definitions follow evo's APE/RPE so numbers agree on the same TUM files:

- ATE translation: RMSE over frames of ``|p_est - p_gt|`` after alignment (metres).
- ATE rotation: RMSE over frames of the angle of ``R_gt^T R_est`` (degrees).
- RPE: for frame pairs ``(i, j)``, the error ``E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j)``;
  translation ``|t(E)|`` and rotation angle of ``R(E)``.

Alignment (estimate mapped onto ground truth, least squares on positions, Umeyama): ``none``,
``se3`` (rotation + translation), ``sim3`` (rotation + translation + scale, evo's ``-as``) or
``posyaw`` (translation + rotation about world z).
"""

from __future__ import annotations

import warnings

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from visslam.core import so3
from visslam.errors import ConfigError

Alignment = Literal["none", "se3", "sim3", "posyaw"]
ALIGNMENTS: tuple[str, ...] = ("none", "se3", "sim3", "posyaw")


def _check_poses(T: NDArray, name: str) -> NDArray[np.float64]:
    T = np.asarray(T, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ConfigError(f"{name}: expected (N, 4, 4) poses, got shape {T.shape}")
    return T


def umeyama_alignment(src_xyz: NDArray, dst_xyz: NDArray, mode: Alignment = "se3") -> NDArray[np.float64]:
    """Transform ``dst_T_src`` minimizing ``sum |dst - (s R src + t)|^2`` (Umeyama 1991).

    Parameters
    ----------
    src_xyz : (N, 3) points to be moved (estimate)
    dst_xyz : (N, 3) target points (ground truth)
    mode : "none" (identity), "se3" (Umeyama/Kabsch rotation + translation, s = 1), "sim3"
        (the same with the scale s, as evo's ``align(correct_scale=True)``) or "posyaw"
        (rotation restricted to the world z axis + translation, s = 1)

    Returns
    -------
    (4, 4) transform ``T = [[s R, t], [0, 1]]`` with ``dst ~= T[:3, :3] src + T[:3, 3]``
    (rigid unless ``mode`` is "sim3"; :func:`alignment_scale` gives ``s``).
    """
    src = np.asarray(src_xyz, dtype=np.float64)
    dst = np.asarray(dst_xyz, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise ConfigError(f"alignment needs two (N, 3) point sets, got {src.shape} and {dst.shape}")
    T = np.eye(4)
    if mode == "none":
        return T
    if mode not in ALIGNMENTS:
        raise ConfigError(f"alignment: unknown mode '{mode}' (choose from {', '.join(ALIGNMENTS)})")
    mu_src, mu_dst = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_src, dst - mu_dst
    if mode in ("se3", "sim3"):
        if src.shape[0] < 3:
            R = np.eye(3)
        else:
            # Kabsch/Umeyama SVD solution (proper rotation, reflections excluded); a nearly straight
            # track leaves the rotation about it poorly defined: any solution aligns it, so no warning
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                R = Rotation.align_vectors(b, a)[0].as_matrix()
    else:
        # closed-form yaw: maximize sum b_xy . Rz(theta) a_xy
        s = np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
        c = np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
        R = Rotation.from_euler("z", np.arctan2(s, c)).as_matrix()
    s = 1.0
    if mode == "sim3":
        # Umeyama's scale: trace(D S) / sigma_src^2 = sum b . (R a) / sum |a|^2
        var = float(np.sum(a * a))
        if not var > 0:
            raise ConfigError("sim3 alignment needs an estimate whose positions are not all the same")
        s = float(np.sum(b * (a @ R.T))) / var
        if not s > 0:
            raise ConfigError(f"sim3 alignment: the least-squares scale is {s:.3g}, not positive")
    T[:3, :3] = s * R
    T[:3, 3] = mu_dst - s * R @ mu_src
    return T


def alignment_scale(align_T: NDArray) -> float:
    """The scale ``s`` of an alignment ``[[s R, t], [0, 1]]`` (1 for a rigid one)."""
    return float(np.cbrt(np.linalg.det(np.asarray(align_T, dtype=np.float64)[:3, :3])))


def apply_alignment(align_T: NDArray, world_T_body: NDArray) -> NDArray[np.float64]:
    """Poses moved by an alignment: positions ``s R p + t``, rotations ``R R_body`` (evo: scale
    the translations, then transform).

    Parameters
    ----------
    align_T : (4, 4) from :func:`umeyama_alignment`
    world_T_body : (N, 4, 4)

    Returns
    -------
    (N, 4, 4) new array
    """
    out = np.asarray(align_T, dtype=np.float64) @ np.asarray(world_T_body, dtype=np.float64)
    s = alignment_scale(align_T)
    if abs(s - 1.0) > 1e-12:  # a similarity: take the scale out of the rotation blocks
        out[:, :3, :3] /= s
    return out


def align_trajectory(est_world_T_imu: NDArray, gt_world_T_imu: NDArray,
                     mode: Alignment = "none") -> NDArray[np.float64]:
    """The estimate moved onto the ground truth by :func:`umeyama_alignment` of positions.

    Parameters
    ----------
    est_world_T_imu, gt_world_T_imu : (N, 4, 4)

    Returns
    -------
    (N, 4, 4) new array, the estimate moved by :func:`apply_alignment`.
    """
    est = _check_poses(est_world_T_imu, "estimate")
    gt = _check_poses(gt_world_T_imu, "ground truth")
    if est.shape != gt.shape:
        raise ConfigError(f"estimate has {est.shape[0]} poses, ground truth {gt.shape[0]}")
    T = umeyama_alignment(est[:, :3, 3], gt[:, :3, 3], mode)
    return apply_alignment(T, est)


def rotation_angle_deg(R: NDArray) -> NDArray[np.float64]:
    """Angle (deg) of rotation matrices (..., 3, 3), i.e. ``|log(R)|``."""
    return np.degrees(np.linalg.norm(so3.log(R), axis=-1))


@dataclass(frozen=True)
class TrajectoryError:
    """Per-frame absolute errors and their RMSEs (see :func:`ate`).

    Attributes
    ----------
    position_error_m : (N,) ``|p_est - p_gt|`` after alignment
    rotation_error_deg : (N,) angle of ``R_gt^T R_est``
    position_rmse_m, rotation_rmse_deg : RMSE over frames
    alignment : the alignment used
    align_T : (4, 4) the transform applied to the estimate (``[[s R, t], [0, 1]]``)
    """

    position_error_m: NDArray[np.float64]
    rotation_error_deg: NDArray[np.float64]
    position_rmse_m: float
    rotation_rmse_deg: float
    alignment: str
    align_T: NDArray[np.float64]


def _rmse(x: NDArray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def ate(est_world_T_imu: NDArray, gt_world_T_imu: NDArray, alignment: Alignment = "none") -> TrajectoryError:
    """Absolute trajectory error (evo APE translation and rotation-angle parts).

    Parameters
    ----------
    est_world_T_imu, gt_world_T_imu : (N, 4, 4) poses at the same timestamps
    alignment : "none", "se3", "sim3" or "posyaw"

    Returns
    -------
    TrajectoryError
    """
    gt = _check_poses(gt_world_T_imu, "ground truth")
    est = _check_poses(est_world_T_imu, "estimate")
    if est.shape != gt.shape:
        raise ConfigError(f"estimate has {est.shape[0]} poses, ground truth {gt.shape[0]}")
    T = umeyama_alignment(est[:, :3, 3], gt[:, :3, 3], alignment)
    aligned = apply_alignment(T, est)
    dp = np.linalg.norm(aligned[:, :3, 3] - gt[:, :3, 3], axis=1)
    dR = rotation_angle_deg(np.swapaxes(gt[:, :3, :3], 1, 2) @ aligned[:, :3, :3])  # log(R_gt^T R_est)
    return TrajectoryError(dp, dR, _rmse(dp), _rmse(dR), alignment, T)


def path_length_m(world_T_imu: NDArray) -> NDArray[np.float64]:
    """Cumulative distance travelled along the positions.

    Parameters
    ----------
    world_T_imu : (N, 4, 4)

    Returns
    -------
    (N,) metres from frame 0 (starts at 0)
    """
    p = np.asarray(world_T_imu, dtype=np.float64)[:, :3, 3]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


@dataclass(frozen=True)
class FinalDrift:
    """Position error at the last frame relative to the distance travelled (see :func:`final_drift`).

    Attributes
    ----------
    error_m : ``|p_est[-1] - p_gt[-1]|``
    path_m : ground-truth path length
    percent : ``100 error_m / path_m`` (NaN for a path of length 0)
    """

    error_m: float
    path_m: float
    percent: float


def final_drift(est_world_T_body: NDArray, gt_world_T_body: NDArray) -> FinalDrift:
    """Final drift: distance between the last estimated and true positions, in % of the truth's
    path length. The two must share their world frame at the start (the origin alignment:
    the truth re-anchored at the first pose, or the run started at the truth's first pose).

    Parameters
    ----------
    est_world_T_body, gt_world_T_body : (N, 4, 4), N >= 1

    Returns
    -------
    FinalDrift
    """
    est = _check_poses(est_world_T_body, "estimate")
    gt = _check_poses(gt_world_T_body, "ground truth")
    if est.shape != gt.shape or est.shape[0] == 0:
        raise ConfigError(f"drift needs as many poses (>= 1) in the estimate ({est.shape[0]}) as in the truth "
                          f"({gt.shape[0]})")
    err = float(np.linalg.norm(est[-1, :3, 3] - gt[-1, :3, 3]))
    path = float(path_length_m(gt)[-1])
    return FinalDrift(err, path, 100.0 * err / path if path > 0 else float("nan"))


def distance_pairs(gt_world_T_imu: NDArray, segment_m: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Frame pairs ``(i, j)``: for every start ``i``, the first ``j`` whose ground-truth
    path length from ``i`` reaches ``segment_m`` (KITTI odometry protocol).

    Parameters
    ----------
    gt_world_T_imu : (N, 4, 4)
    segment_m : segment length (m), > 0

    Returns
    -------
    i, j : (P,) int64 arrays (empty when the trajectory is shorter than ``segment_m``)
    """
    if segment_m <= 0:
        raise ConfigError(f"RPE segment length must be > 0 m, got {segment_m}")
    s = path_length_m(gt_world_T_imu)
    j = np.searchsorted(s, s + segment_m, side="left")
    i = np.arange(s.size)
    keep = j < s.size
    return i[keep].astype(np.int64), j[keep].astype(np.int64)


def frame_pairs(n_frames: int, delta: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """All pairs ``(i, i + delta)`` within ``n_frames``.

    Returns
    -------
    i, j : (max(n_frames - delta, 0),) int64 arrays
    """
    if delta < 1:
        raise ConfigError(f"RPE frame delta must be >= 1, got {delta}")
    i = np.arange(max(n_frames - delta, 0), dtype=np.int64)
    return i, i + delta


@dataclass(frozen=True)
class RelativeError:
    """Relative pose errors over one segment definition (see :func:`rpe`).

    Attributes
    ----------
    label : e.g. "10m" or "1f"
    n_pairs : number of frame pairs
    translation_rmse_m, rotation_rmse_deg : RMSE over pairs of ``|t(E)|`` and angle of ``R(E)``
    translation_percent : mean of ``100 |t(E)| / segment length`` (distance segments only, else NaN)
    rotation_deg_per_m : mean of angle / segment length (distance segments only, else NaN)
    translation_error_m, rotation_error_deg : (n_pairs,) per pair
    """

    label: str
    n_pairs: int
    translation_rmse_m: float
    rotation_rmse_deg: float
    translation_percent: float
    rotation_deg_per_m: float
    translation_error_m: NDArray[np.float64]
    rotation_error_deg: NDArray[np.float64]


def relative_errors(est_world_T_imu: NDArray, gt_world_T_imu: NDArray, i: NDArray,
                    j: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Translation (m) and rotation (deg) of ``E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j)`` per pair.

    Parameters
    ----------
    est_world_T_imu, gt_world_T_imu : (N, 4, 4)
    i, j : (P,) frame indices

    Returns
    -------
    (P,), (P,)
    """
    est = _check_poses(est_world_T_imu, "estimate")
    gt = _check_poses(gt_world_T_imu, "ground truth")
    d_est = np.linalg.inv(est[i]) @ est[j]
    d_gt = np.linalg.inv(gt[i]) @ gt[j]
    E = np.linalg.inv(d_gt) @ d_est
    return np.linalg.norm(E[:, :3, 3], axis=1), rotation_angle_deg(E[:, :3, :3])


def rpe(est_world_T_imu: NDArray, gt_world_T_imu: NDArray, *,
        segments_m: tuple[float, ...] = (10.0, 20.0, 30.0, 40.0, 50.0),
        frame_deltas: tuple[int, ...] = (1,)) -> list[RelativeError]:
    """Relative pose error over distance segments and over frame deltas.

    Parameters
    ----------
    est_world_T_imu, gt_world_T_imu : (N, 4, 4)
    segments_m : segment lengths (m) measured along the ground truth
    frame_deltas : frame offsets

    Returns
    -------
    list of RelativeError, distance segments first; segments longer than the path give
    ``n_pairs == 0`` and NaN statistics.
    """
    est = _check_poses(est_world_T_imu, "estimate")
    gt = _check_poses(gt_world_T_imu, "ground truth")
    if est.shape != gt.shape:
        raise ConfigError(f"estimate has {est.shape[0]} poses, ground truth {gt.shape[0]}")
    out: list[RelativeError] = []
    nan = float("nan")
    for L in segments_m:
        i, j = distance_pairs(gt, float(L))
        t, r = relative_errors(est, gt, i, j)
        out.append(RelativeError(f"{L:g}m", int(i.size), _rmse(t), _rmse(r),
                                 float(np.mean(100.0 * t / L)) if t.size else nan,
                                 float(np.mean(r / L)) if r.size else nan, t, r))
    for d in frame_deltas:
        i, j = frame_pairs(est.shape[0], int(d))
        t, r = relative_errors(est, gt, i, j)
        out.append(RelativeError(f"{d}f", int(i.size), _rmse(t), _rmse(r), nan, nan, t, r))
    return out


@dataclass(frozen=True)
class MapError:
    """Landmark position errors (see :func:`map_error`).

    Attributes
    ----------
    error_m : (M,) ``|m_est - m_true|``, NaN where not initialized
    n_mapped : landmarks with an estimate
    rmse_m, median_m, p90_m, max_m : statistics over mapped landmarks
    """

    error_m: NDArray[np.float64]
    n_mapped: int
    rmse_m: float
    median_m: float
    p90_m: float
    max_m: float


def map_error(m_world_est: NDArray, m_world_true: NDArray,
              initialized: NDArray | None = None) -> MapError:
    """Per-landmark position error and its distribution.

    Parameters
    ----------
    m_world_est, m_world_true : (M, 3)
    initialized : (M,) bool, or None to use the finite estimates

    Returns
    -------
    MapError with ``error_m`` (M,)
    """
    est = np.asarray(m_world_est, dtype=np.float64)
    true = np.asarray(m_world_true, dtype=np.float64)
    if est.shape != true.shape or est.ndim != 2 or est.shape[1] != 3:
        raise ConfigError(f"landmarks: estimate {est.shape} and truth {true.shape} must both be (M, 3)")
    ok = np.all(np.isfinite(est), axis=1)
    if initialized is not None:
        ok &= np.asarray(initialized, dtype=bool)
    err = np.full(est.shape[0], np.nan)
    err[ok] = np.linalg.norm(est[ok] - true[ok], axis=1)
    e = err[ok]
    nan = float("nan")
    return MapError(err, int(ok.sum()), _rmse(e),
                    float(np.median(e)) if e.size else nan,
                    float(np.percentile(e, 90)) if e.size else nan,
                    float(e.max()) if e.size else nan)
