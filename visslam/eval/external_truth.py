"""Evaluation of a run against external truth poses (a TUM or KITTI file): what ``visslam eval``
reports when the truth is a trajectory and not a generated file.

1. pairing (:mod:`visslam.eval.association`): TUM by nearest time stamp; KITTI poses by the
   stamps of a times file, or by frame index;
2. the frame compared: the truth's own (``imu``, or ``cam`` = the left camera, whose estimate
   is ``world_T_imu @ imu_T_cam`` with the run's extrinsic);
3. the origin alignment: the truth's world is arbitrary (KITTI: cam0 at frame 0), so the truth
   is re-anchored to make its first paired pose coincide with the estimate's
   (``gt <- est_0 gt_0^-1 gt``, evo's ``--align_origin`` seen from the other side: the
   errors are the same);
4. the numbers: ATE (re-anchored, and with ``alignment``), RPE, the KITTI odometry error, the
   final drift and the pose NEES (covariance carried to the compared frame, plus the truth's
   own covariance) with chi-square verdicts, and NIS. No map error: there is no landmark truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.errors import ConfigError, DatasetError
from visslam.eval import association
from visslam.eval import consistency as C
from visslam.eval import kitti_metric, metrics
from visslam.eval.run_eval import POSE_DOF, checks_table, format_errors, gate_probability, nees_blocks
from visslam.filter.result import FilterResult
from visslam.io.trajectory_files import PoseFile

TruthFrame = Literal["imu", "cam"]
TRUTH_FRAMES: tuple[str, ...] = ("imu", "cam")
FRAME_NAMES = {"imu": "the IMU", "cam": "the left camera"}


@dataclass(frozen=True)
class PoseTruth:
    """External truth poses paired with a run's frames.

    Attributes
    ----------
    frames : (K,) int64 run frame of each pair
    world_T_body : (K, 4, 4) truth pose of each pair, in the file's world frame
    body : "imu" or "cam" (the left camera)
    pairing : how the pairs were made, for the report
    n_run_frames : frames of the run
    n_truth_poses : poses in the truth file
    """

    frames: NDArray[np.int64]
    world_T_body: NDArray[np.float64]
    body: TruthFrame
    pairing: str
    n_run_frames: int
    n_truth_poses: int

    @property
    def n_pairs(self) -> int:
        return int(self.frames.size)

    @property
    def n_left_out(self) -> int:
        """Run frames without a truth pose."""
        return self.n_run_frames - int(np.unique(self.frames).size)


def pair_truth(pose_file: PoseFile, run_stamps_s: NDArray, *, body: TruthFrame = "imu",
               max_dt_s: float = association.DEFAULT_MAX_DT_S, times_s: NDArray | None = None,
               times_name: str = "times file") -> PoseTruth:
    """Pair a truth file's poses with a run's frames.

    Parameters
    ----------
    pose_file : the truth (TUM or KITTI poses)
    run_stamps_s : (N,) the run's frame times
    body : the frame the truth poses are of, "imu" or "cam"
    max_dt_s : largest time difference of a pair (time-stamp pairing)
    times_s : (K,) time stamps of KITTI poses (a ``times.txt``), or None for frame-index pairing;
        relative times (first ~0) are put on the run's clock (:func:`association.relative_times_offset`)
    times_name : how to name the times file in messages

    Returns
    -------
    PoseTruth

    Raises
    ------
    ConfigError
        a times file for a TUM file or of another length than the poses, or no pair at all.
    """
    if body not in TRUTH_FRAMES:
        raise ConfigError(f"truth frame must be one of {', '.join(TRUTH_FRAMES)}, got {body!r}")
    run = np.asarray(run_stamps_s, dtype=np.float64)
    if pose_file.kind == "tum":
        if times_s is not None:
            raise ConfigError(f"{times_name}: a TUM file ({pose_file.path}) carries its own time stamps; "
                              "a times file goes with KITTI poses")
        frames, rows = association.associate_by_time(run, pose_file.timestamps_s, max_dt_s)
        how = f"by time stamp (nearest within {max_dt_s:g} s)"
    elif times_s is not None:
        t = np.asarray(times_s, dtype=np.float64)
        if t.size != pose_file.n_poses:
            raise ConfigError(f"{times_name}: {t.size} time stamps for the {pose_file.n_poses} poses of "
                              f"{pose_file.path}")
        offset = association.relative_times_offset(t, run)
        frames, rows = association.associate_by_time(run, t + offset, max_dt_s)
        how = f"by time stamp (nearest within {max_dt_s:g} s)" + (
            f"; relative times offset by the run's first time stamp {offset:.6f} s" if offset else "")
    else:
        frames, rows = association.associate_by_index(run.size, pose_file.n_poses)
        how = "by frame index (truth line k = run frame k)"
    if frames.size == 0:
        span = (f"run {run[0]:.6f}..{run[-1]:.6f} s" if run.size else "run has no frames")
        raise ConfigError(f"{pose_file.path}: no truth pose pairs with a run frame {how} ({span})")
    return PoseTruth(frames, pose_file.world_T_body[rows], body, how, int(run.size), pose_file.n_poses)


def body_poses(world_T_imu: NDArray, body: TruthFrame, imu_T_cam: NDArray | None) -> NDArray[np.float64]:
    """The estimate as poses of ``body``: ``world_T_imu`` or ``world_T_imu @ imu_T_cam``.

    Parameters
    ----------
    world_T_imu : (K, 4, 4)
    body : "imu" or "cam"
    imu_T_cam : (4, 4) the run's extrinsic (needed for "cam")

    Returns
    -------
    (K, 4, 4) new array
    """
    T = np.array(world_T_imu, dtype=np.float64)
    if body == "imu":
        return T
    if imu_T_cam is None:
        raise ConfigError("comparing camera poses needs the run's extrinsic (results key 'imu_T_cam')")
    return T @ np.asarray(imu_T_cam, dtype=np.float64)


def body_covariance(pose_covariance: NDArray, body: TruthFrame, imu_T_cam: NDArray | None) -> NDArray[np.float64]:
    """The run's pose covariance (K, 6, 6) carried to the poses of ``body`` (see
    :func:`visslam.eval.consistency.transport_pose_covariance`)."""
    P = np.asarray(pose_covariance, dtype=np.float64)
    if body == "imu":
        return P.copy()
    if imu_T_cam is None:
        raise ConfigError("comparing camera poses needs the run's extrinsic (results key 'imu_T_cam')")
    return C.transport_pose_covariance(P, imu_T_cam)


def anchor_truth(est_world_T_body: NDArray, gt_world_T_body: NDArray) -> NDArray[np.float64]:
    """The truth moved into the estimate's world: ``est_0 gt_0^-1 gt``, so both start at the
    same pose.

    Parameters
    ----------
    est_world_T_body, gt_world_T_body : (K, 4, 4), K >= 1

    Returns
    -------
    (K, 4, 4) new array
    """
    est = np.asarray(est_world_T_body, dtype=np.float64)
    gt = np.asarray(gt_world_T_body, dtype=np.float64)
    return (est[0] @ se3.inverse(gt[0])) @ gt


@dataclass(frozen=True)
class TruthEvaluation:
    """Everything ``visslam eval`` reports for a run against external truth poses.

    Attributes
    ----------
    truth : the pairing
    timestamps_s : (K,) run time of each pair
    est_world_T_body : (K, 4, 4) the estimate as compared (poses of ``truth.body``)
    gt_world_T_body : (K, 4, 4) the truth re-anchored at the first pair
    pose_covariance : (K, 6, 6) the run's covariance of ``est_world_T_body`` plus the truth's
    ate, ate_aligned : origin-aligned and ``alignment``-aligned ATE
    rpe : RPE rows
    kitti : the KITTI odometry error
    drift : final drift after the origin alignment
    pose_nees : block -> (K,) NEES (empty without a pose covariance)
    checks : chi-square tests (pose blocks at checkpoints, NIS)
    """

    truth: PoseTruth
    timestamps_s: NDArray[np.float64]
    est_world_T_body: NDArray[np.float64]
    gt_world_T_body: NDArray[np.float64]
    pose_covariance: NDArray[np.float64]
    ate: metrics.TrajectoryError
    ate_aligned: metrics.TrajectoryError
    rpe: list[metrics.RelativeError]
    kitti: kitti_metric.KittiOdometryError
    drift: metrics.FinalDrift
    pose_nees: dict[str, NDArray[np.float64]]
    checks: list[C.ConsistencyCheck]
    no_covariance: tuple[str, ...] = ()  # pose rows of an external run without a pose covariance


def evaluate_against_poses(result: FilterResult, truth: PoseTruth, *, alpha: float = 0.01,
                           alignment: metrics.Alignment = "se3",
                           segments_m: tuple[float, ...] = (10.0, 20.0, 30.0, 40.0, 50.0),
                           frame_deltas: tuple[int, ...] = (1, 10), checkpoint_count: int = 10,
                           truth_covariance: NDArray | None = None) -> TruthEvaluation:
    """Score ``result`` against paired truth poses (see the module docstring).

    Parameters
    ----------
    result : the run
    truth : from :func:`pair_truth`
    alpha : significance of the chi-square tests
    alignment : of the second ATE row ("none", "se3", "sim3", "posyaw"), after the origin alignment
    segments_m, frame_deltas : RPE segments (m of truth path) and deltas (pairs)
    checkpoint_count : pairs where the pose NEES is tested (evenly spread, Bonferroni)
    truth_covariance : (6, 6) the truth's own pose covariance, added before the NEES

    Returns
    -------
    TruthEvaluation
    """
    from visslam.eval.estimate_result import missing_covariances

    if truth.n_pairs == 0:
        raise ConfigError("no truth pose pairs with a run frame")
    if int(truth.frames.max()) >= result.n_frames:
        raise ConfigError(f"truth pairs refer to frame {int(truth.frames.max())}, the run has {result.n_frames}")
    f = truth.frames
    est = body_poses(result.world_T_imu[f], truth.body, result.imu_T_cam)
    gt = anchor_truth(est, truth.world_T_body)
    P = body_covariance(result.pose_covariance[f], truth.body, result.imu_T_cam)
    nees = nees_blocks(est, gt, P, truth_covariance)  # P + Q_truth: the truth is a measurement too
    if truth_covariance is not None:
        P = P + truth_covariance
    ks = C.default_checkpoints(truth.n_pairs, checkpoint_count)
    checks = [C.checkpoint_test(v[None, :], POSE_DOF[b], b, alpha, ks) for b, v in nees.items()]
    if result.nis.size:
        checks.append(C.pooled_test(result.nis, 4, "nis", alpha, gate_probability(result)))
    return TruthEvaluation(
        truth=truth, timestamps_s=np.asarray(result.timestamps_s)[f], est_world_T_body=est, gt_world_T_body=gt,
        pose_covariance=P,
        ate=metrics.ate(est, gt, "none"), ate_aligned=metrics.ate(est, gt, alignment),
        rpe=metrics.rpe(est, gt, segments_m=segments_m, frame_deltas=frame_deltas),
        kitti=kitti_metric.kitti_odometry_error(est, gt), drift=metrics.final_drift(est, gt),
        pose_nees=nees, checks=checks,
        no_covariance=tuple(q for q in missing_covariances(result) if q in POSE_DOF))


def format_pairing(truth: PoseTruth) -> str:
    """One line: what was paired and what was left out."""
    return (f"truth poses of {FRAME_NAMES[truth.body]}: {truth.n_pairs} pairs {truth.pairing}; "
            f"{truth.n_left_out} of {truth.n_run_frames} run frames without truth left out, "
            f"{truth.n_truth_poses} truth poses in the file")


def format_truth_evaluation(ev: TruthEvaluation) -> str:
    """The one-screen report of ``visslam eval`` against external truth poses."""
    k = ev.kitti
    lines = [format_pairing(ev.truth), format_errors([ev.ate, ev.ate_aligned], ev.rpe, None)]
    if k.n_subsequences:
        lines.append(f"KITTI odometry {k.n_subsequences} subsequences of 100..800 m: translation "
                     f"{k.translation_percent:.3f} %, rotation {k.rotation_deg_per_100m:.4f} deg/100m")
    else:
        lines.append("KITTI odometry -: the truth path is shorter than 100 m")
    d = ev.drift
    pct = f"{d.percent:.3f} %" if np.isfinite(d.percent) else "-"
    lines.append(f"drift          final position error {d.error_m:.4f} m over a {d.path_m:.1f} m truth path: {pct}")
    lines.append("map            no landmark truth: map error and landmark NEES not computed")
    notes = ["align none: the truth re-anchored at the first pair (evo --align_origin)"]
    have = {c.quantity for c in ev.checks}
    if have & set(POSE_DOF):
        notes.append(f"pose rows: NEES of {FRAME_NAMES[ev.truth.body]}'s pose at checkpoints vs chi2(n) (Bonferroni), "
                     "worst checkpoint shown")
    else:
        notes.append("no pose NEES: the run has no pose covariance")
    if "nis" in have:
        notes.append("nis row: average of all samples (truncated at the gate)")
    alpha = f" (alpha = {ev.checks[0].alpha:g})" if ev.checks else ""
    return "\n".join(lines + ["", "consistency" + alpha, checks_table(ev.checks, ev.no_covariance), "; ".join(notes)])
