"""Evaluation of one filter run against ground truth: the numbers of ``visslam eval``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError
from visslam.eval import consistency as C
from visslam.eval import metrics
from visslam.filter.result import FilterResult
from visslam.io.dataset import GroundTruth, Observations

POSE_DOF = {"pose": 6, "position": 3, "rotation": 3}
DEFAULT_SEGMENTS_M = (10.0, 20.0, 30.0, 40.0, 50.0)
DEFAULT_GATE = 0.999  # the filter's default, used when a results file does not say


def gate_probability(result: FilterResult) -> float | None:
    """The gate probability the run used (from ``info``), or the filter default."""
    value = result.info.get("gate_probability")
    try:
        g = float(value) if value is not None else DEFAULT_GATE
    except ValueError:
        g = DEFAULT_GATE
    return g if g < 1.0 else None


def has_pose_covariance(pose_covariance: NDArray) -> bool:
    """False when a run held its poses fixed (zero covariance, e.g. mapping) or has no pose
    covariance (NaN, e.g. a batch solved without marginals)."""
    P = np.asarray(pose_covariance)
    finite = np.isfinite(P)
    return bool(finite.any() and np.any(P[finite]))


def nees_blocks(est_world_T_body: NDArray, gt_world_T_body: NDArray, pose_covariance: NDArray,
                truth_covariance: NDArray | None = None) -> dict[str, NDArray[np.float64]]:
    """Per-pose NEES (N,) of the full pose and its position and rotation blocks, with the
    truth's own covariance (6, 6) added to ``pose_covariance`` (N, 6, 6) when given; empty
    without a pose covariance (:func:`has_pose_covariance`)."""
    if not has_pose_covariance(pose_covariance):
        return {}
    P = pose_covariance if truth_covariance is None else pose_covariance + truth_covariance  # P + Q_truth
    return {b: C.pose_nees(est_world_T_body, gt_world_T_body, P, b) for b in POSE_DOF}


def pose_nees_blocks(result: FilterResult, truth: GroundTruth,
                     truth_covariance: NDArray | None = None) -> dict[str, NDArray[np.float64]]:
    """Per-frame NEES (N,) of the full pose and its position and rotation blocks (see
    :func:`nees_blocks`)."""
    return nees_blocks(result.world_T_imu, truth.world_T_imu, result.pose_covariance, truth_covariance)


def landmark_chart_nees(result: FilterResult, truth: GroundTruth) -> NDArray[np.float64]:
    """(M,) NEES of the landmarks in their own chart, ``theta(m_true) - theta`` against the
    chart covariance; all NaN when the run has no chart data or its chart is Cartesian (then it
    equals the landmark NEES)."""
    chart_name = result.info.get("landmark_chart", "cartesian")
    M = result.m_world.shape[0]
    if result.landmark_chart_coordinates is None or chart_name == "cartesian":
        return np.full(M, np.nan)
    from visslam.filter.charts import get_chart

    chart = get_chart(chart_name)
    theta_true = chart.coordinates(truth.m_world, result.landmark_anchors)
    return C.landmark_nees(result.landmark_chart_coordinates, theta_true, result.landmark_chart_covariance,
                           result.landmark_initialized)


def outlier_initialized(result: FilterResult, truth: GroundTruth, observations: Observations) -> NDArray[np.bool_]:
    """(M,) landmarks the filter initialized from an observation the ground truth flags as an
    outlier (a mismatch: no gate can reject the observation that creates a landmark)."""
    M = result.m_world.shape[0]
    out = np.zeros(M, bool)
    f = result.landmark_init_frame
    if f is None or truth.outlier.size != len(observations):
        return out
    key = observations.frame * M + observations.landmark
    order = np.argsort(key, kind="stable")
    j = np.flatnonzero(f >= 0)
    pos = np.searchsorted(key[order], f[j] * M + j)
    pos = np.minimum(pos, max(len(key) - 1, 0))
    found = key[order][pos] == f[j] * M + j
    out[j[found]] = truth.outlier[order[pos[found]]]
    return out


def clean_landmark_nees(result: FilterResult, truth: GroundTruth, observations: Observations | None,
                        lm: NDArray, lm_chart: NDArray) -> NDArray[np.float64]:
    """The landmark NEES (in the chart when it has one) without the landmarks initialized from a
    flagged outlier; all NaN when that cannot be told (no observations or init frames)."""
    if observations is None or result.landmark_init_frame is None:
        return np.full(result.m_world.shape[0], np.nan)
    base = lm_chart if np.isfinite(lm_chart).any() else lm
    return np.where(outlier_initialized(result, truth, observations), np.nan, base)


def check_match(result: FilterResult, truth: GroundTruth) -> None:
    """Raise ConfigError when the result and the ground truth are of different datasets."""
    if truth.world_T_imu.shape[0] != result.n_frames:
        raise ConfigError(f"results have {result.n_frames} frames but the truth has {truth.world_T_imu.shape[0]}")
    if truth.m_world.shape[0] != result.m_world.shape[0]:
        raise ConfigError(f"results have {result.m_world.shape[0]} landmarks but the truth has {truth.m_world.shape[0]}")


@dataclass(frozen=True)
class RunEvaluation:
    """Everything ``visslam eval`` reports for one run."""

    ate: metrics.TrajectoryError
    ate_aligned: metrics.TrajectoryError
    rpe: list[metrics.RelativeError]
    map: metrics.MapError
    pose_nees: dict[str, NDArray[np.float64]]
    landmark_nees: NDArray[np.float64]
    checks: list[C.ConsistencyCheck]
    no_covariance: tuple[str, ...] = ()  # quantities an external run gave no covariance for


def no_covariance_rows(quantities: tuple[str, ...]) -> str:
    """Rows of the consistency table (as :func:`consistency.format_checks`) for quantities
    without a covariance: "no covariance" in the verdict column, the numbers left blank."""
    dof = {**POSE_DOF, "landmark": 3}
    return "\n".join(f"{q:<10} {dof.get(q, 0):>3} {'-':>7} {'-':>9} {'-':>21}  {'-':>6}  no covariance"
                     for q in quantities)


def checks_table(checks: list[C.ConsistencyCheck], no_covariance: tuple[str, ...]) -> str:
    """The consistency table with the "no covariance" rows after the tested quantities."""
    table = C.format_checks(checks)
    return table + ("\n" + no_covariance_rows(no_covariance) if no_covariance else "")


def evaluate_run(result: FilterResult, truth: GroundTruth, *, alpha: float = 0.01,
                 alignment: metrics.Alignment = "se3",
                 segments_m: tuple[float, ...] = DEFAULT_SEGMENTS_M,
                 frame_deltas: tuple[int, ...] = (1, 10),
                 checkpoints: NDArray | None = None, observations: Observations | None = None,
                 truth_covariance: NDArray | None = None) -> RunEvaluation:
    """ATE (unaligned and with ``alignment``), RPE, map error and the single-run consistency
    checks: pose NEES at checkpoints against the chi2(n) interval (N = 1, Bonferroni),
    pooled landmark NEES and pooled (gate-aware) NIS. ``truth_covariance`` (6, 6), the truth's
    own pose error, is added to the pose covariance before the NEES."""
    from visslam.eval.estimate_result import missing_covariances

    check_match(result, truth)
    est, gt = result.world_T_imu, truth.world_T_imu
    nees = pose_nees_blocks(result, truth, truth_covariance)
    lm = C.landmark_nees(result.m_world, truth.m_world, result.landmark_covariance, result.landmark_initialized)
    checks = [C.checkpoint_test(v[None, :], POSE_DOF[b], b, alpha, checkpoints) for b, v in nees.items()]
    if np.isfinite(lm).any():  # modes without landmarks (predict) have nothing to test here
        checks.append(C.pooled_test(lm, 3, "landmark", alpha))
    lm_chart = landmark_chart_nees(result, truth)
    if np.isfinite(lm_chart).any():
        checks.append(C.pooled_test(lm_chart, 3, "lm (chart)", alpha))
    lm_clean = clean_landmark_nees(result, truth, observations, lm, lm_chart)
    if np.isfinite(lm_clean).any() and np.count_nonzero(np.isfinite(lm_clean)) < np.count_nonzero(np.isfinite(lm)):
        checks.append(C.pooled_test(lm_clean, 3, "lm clean", alpha))
    if result.nis.size:
        checks.append(C.pooled_test(result.nis, 4, "nis", alpha, gate_probability(result)))
    return RunEvaluation(
        ate=metrics.ate(est, gt, "none"),
        ate_aligned=metrics.ate(est, gt, alignment),
        rpe=metrics.rpe(est, gt, segments_m=segments_m, frame_deltas=frame_deltas),
        map=metrics.map_error(result.m_world, truth.m_world, result.landmark_initialized),
        pose_nees=nees,
        landmark_nees=lm,
        checks=checks,
        no_covariance=tuple(q for q in missing_covariances(result) if q != "landmark" or result.landmark_initialized.any()),
    )


def format_errors(ate: list[metrics.TrajectoryError], rpe: list[metrics.RelativeError],
                  map_err: metrics.MapError | None) -> str:
    """Fixed-width tables of ATE, RPE and map error."""
    lines = ["ATE            position RMSE [m]   rotation RMSE [deg]"]
    for a in ate:
        lines.append(f"  align {a.alignment:<7} {a.position_rmse_m:>17.4f} {a.rotation_rmse_deg:>21.4f}")
    lines.append("RPE            pairs   trans RMSE [m]   rot RMSE [deg]   trans [%]   rot [deg/m]")
    for r in rpe:
        pct = f"{r.translation_percent:>11.3f}" if np.isfinite(r.translation_percent) else f"{'-':>11}"
        per_m = f"{r.rotation_deg_per_m:>13.5f}" if np.isfinite(r.rotation_deg_per_m) else f"{'-':>13}"
        lines.append(f"  {r.label:<11} {r.n_pairs:>6} {r.translation_rmse_m:>16.4f} {r.rotation_rmse_deg:>16.4f}"
                     f" {pct} {per_m}")  # frame-delta rows have no length to normalize by
    if map_err is not None and map_err.n_mapped == 0:
        lines.append("map            no landmarks mapped")
    elif map_err is not None:
        lines.append(f"map            {map_err.n_mapped} landmarks: RMSE {map_err.rmse_m:.4f} m, median "
                     f"{map_err.median_m:.4f} m, 90% {map_err.p90_m:.4f} m, max {map_err.max_m:.4f} m")
    return "\n".join(lines)


def format_evaluation(ev: RunEvaluation) -> str:
    """The one-screen report of ``visslam eval``."""
    cons = checks_table(ev.checks, ev.no_covariance)
    have = {c.quantity for c in ev.checks}
    notes = []
    if have & set(POSE_DOF):
        notes.append("pose rows: single-run NEES at checkpoints vs chi2(n) (Bonferroni), worst checkpoint shown")
    if "lm (chart)" in have:
        notes.append("lm (chart): landmark NEES in the chart's own coordinates (where its Gaussian lives)")
    if "lm clean" in have:
        notes.append("lm clean: the same without landmarks initialized from a flagged outlier observation")
    if have & {"landmark", "nis"}:
        notes.append("landmark/nis rows: average of all samples" + (" (nis truncated at the gate)" if "nis" in have else ""))
    notes.append(">q99: share of single values above the chi-square 99% quantile (1% expected)")
    return "\n".join([format_errors([ev.ate, ev.ate_aligned], ev.rpe, ev.map), "", "consistency (alpha = "
                      f"{ev.checks[0].alpha:g})" if ev.checks else "consistency", cons, "; ".join(notes)])
