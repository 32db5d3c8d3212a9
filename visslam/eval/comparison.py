"""Estimators x scenarios: one summary per Monte Carlo study (built-in, ``--command`` or
``visslam.testing``), the comparison table in a tidy (CSV) and a compact (Markdown, LaTeX)
shape, and the per-run values the box / violin plots show (as evo_res and
rpg_trajectory_evaluation compare estimators)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from visslam.eval.consistency import ConsistencyCheck, default_checkpoints
from visslam.eval.montecarlo import MonteCarloResult, consistency_checks
from visslam.eval.run_eval import POSE_DOF
from visslam.filter.msckf import options as msckf_options

TABLE_QUANTITIES = ("pose", "position", "rotation", "landmark", "nis")


def study_label(mc: MonteCarloResult) -> str:
    """An estimator's name: the label a study was given (``visslam.testing``), the program of
    an external study (``montecarlo --command``), else its filter variant and landmark chart
    (slam) or its mode."""
    if mc.info.get("label"):
        return mc.info["label"]
    if mc.mode == "external":  # visslam montecarlo --command: the user's program
        return mc.info.get("filter", "external")
    if mc.mode != "slam":
        return mc.mode
    chart = {"cartesian": "xyz", "inverse_depth": "idp"}.get(mc.info.get("landmark_chart", "cartesian"), "?")
    return f"{mc.info.get('filter', 'ekf')}+{chart}{msckf_options.label_suffix(mc.info)}"


def scenario_label(mc: MonteCarloResult) -> str:
    """A scenario's name: its file name without the suffix."""
    return Path(mc.scenario).stem or mc.scenario


@dataclass(frozen=True)
class StudySummary:
    """One estimator on one scenario.

    Attributes
    ----------
    scenario, estimator : names
    runs, frames : R and N
    checks : quantity -> its chi-square test (pose blocks at the checkpoints, Bonferroni)
    ate_position_m, ate_rotation_deg : (R,) per run
    pose_anees_per_run : (R,) each run's pose NEES (6 dof) averaged over its frames (NaN without
        a pose covariance)
    landmark_anees_per_run : (R,) each run's landmark NEES (3 dof) averaged over its landmarks
    """

    scenario: str
    estimator: str
    runs: int
    frames: int
    checks: dict[str, ConsistencyCheck]
    ate_position_m: NDArray[np.float64]
    ate_rotation_deg: NDArray[np.float64]
    pose_anees_per_run: NDArray[np.float64]
    landmark_anees_per_run: NDArray[np.float64]


def _finite_mean(a: NDArray, axis: int) -> NDArray[np.float64]:
    a = np.asarray(a, dtype=np.float64)
    n = np.sum(np.isfinite(a), axis=axis)
    with np.errstate(invalid="ignore"):
        return np.where(n > 0, np.nansum(a, axis=axis) / np.maximum(n, 1), np.nan)


def summarize(mc: MonteCarloResult, label: str | None = None, alpha: float = 0.01,
              n_checkpoints: int = 10) -> StudySummary:
    """The summary of one study (verdicts as ``visslam montecarlo`` computes them)."""
    N = int(mc.timestamps_s.shape[0])
    checks = {c.quantity: c for c in consistency_checks(mc, alpha, default_checkpoints(N, n_checkpoints))}
    lm = np.full(mc.n_runs, np.nan)
    if mc.landmark_nees.size:
        for r in range(mc.n_runs):
            x = mc.landmark_nees[mc.landmark_run == r]
            x = x[np.isfinite(x)]
            lm[r] = x.mean() if x.size else np.nan
    return StudySummary(
        scenario=scenario_label(mc), estimator=label or study_label(mc), runs=mc.n_runs, frames=N, checks=checks,
        ate_position_m=np.asarray(mc.ate_position_m, dtype=np.float64),
        ate_rotation_deg=np.asarray(mc.ate_rotation_deg, dtype=np.float64),
        pose_anees_per_run=_finite_mean(mc.pose_nees[:, 0, :], axis=1), landmark_anees_per_run=lm)


def _stat(x: NDArray, f) -> float:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(f(x)) if x.size else float("nan")


def tidy_table(summaries: list[StudySummary]) -> tuple[list[str], list[list]]:
    """One row per (scenario, estimator), every number in its own column (for CSV)."""
    headers = ["scenario", "estimator", "runs", "frames", "ate_position_mean_m", "ate_position_median_m",
               "ate_rotation_mean_deg"]
    for q in TABLE_QUANTITIES:
        headers += [f"{q}_anees", f"{q}_lo", f"{q}_hi", f"{q}_verdict"]
    rows = []
    for s in summaries:
        row = [s.scenario, s.estimator, s.runs, s.frames, _stat(s.ate_position_m, np.mean),
               _stat(s.ate_position_m, np.median), _stat(s.ate_rotation_deg, np.mean)]
        for q in TABLE_QUANTITIES:
            c = s.checks.get(q)
            row += [c.anees, c.lo, c.hi, c.verdict] if c is not None else [float("nan")] * 3 + ["-"]
        rows.append(row)
    return headers, rows


def compact_table(summaries: list[StudySummary]) -> tuple[list[str], list[list]]:
    """One row per (scenario, estimator), one ``ANEES verdict`` cell per quantity (Markdown, LaTeX)."""
    headers = ["scenario", "estimator", "runs", "ATE [m]", "ATE [deg]"] + [f"{q} ANEES" for q in TABLE_QUANTITIES]
    rows = []
    for s in summaries:
        row = [s.scenario, s.estimator, s.runs, _stat(s.ate_position_m, np.mean), _stat(s.ate_rotation_deg, np.mean)]
        for q in TABLE_QUANTITIES:
            c = s.checks.get(q)
            row.append("-" if c is None or not np.isfinite(c.anees) else
                       f"{c.anees:.3g} {c.verdict} [{c.lo:.3g}, {c.hi:.3g}]")
        rows.append(row)
    return headers, rows


def distributions(summaries: list[StudySummary], what: str) -> dict[str, dict[str, NDArray[np.float64]]]:
    """scenario -> estimator -> per-run values of ``what``: "ate" (position, m), "ate_rotation"
    (deg), "pose_anees" or "landmark_anees" (each run's average NEES); runs without a value
    (NaN) left out."""
    field = {"ate": "ate_position_m", "ate_rotation": "ate_rotation_deg", "pose_anees": "pose_anees_per_run",
             "landmark_anees": "landmark_anees_per_run"}[what]
    out: dict[str, dict[str, NDArray]] = {}
    for s in summaries:
        x = np.asarray(getattr(s, field), dtype=np.float64)
        out.setdefault(s.scenario, {})[s.estimator] = x[np.isfinite(x)]
    return out


DOF = {"pose_anees": POSE_DOF["pose"], "landmark_anees": 3}
