"""Every estimator on one file against external truth poses: the rows of ``visslam benchmark``,
their scores and the table (pure functions, except :func:`run_row` and :func:`machine_lines`).

A row is a name, the mode it runs (``predict``, ``slam`` or ``batch``) and the options it sets
on top of the user's run options, by the option names (``argparse`` dests) of ``visslam run``:
the command line builds each row's :class:`~visslam.filter.config.FilterConfig` with ``visslam
run``'s own ``build_config`` from :func:`row_options`, and :func:`run_row` calls the same library
function as ``visslam run`` (:func:`visslam.filter.run.run_filter`) or ``visslam smooth``
(:func:`visslam.batch.smoother.smooth`), so defaults, config files and the doctor's extrinsic fix
apply alike. Each result is scored by :func:`visslam.eval.external_truth.evaluate_against_poses`
with the defaults of ``visslam eval --truth`` (alignment se3, alpha 0.01, 10 checkpoints).
"""

from __future__ import annotations

import csv
import io
import math
import os
import platform
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.errors import ConfigError
from visslam.eval.external_truth import TruthEvaluation
from visslam.eval.metrics import apply_alignment
from visslam.filter.charts import CHARTS, DEFAULT_CHART
from visslam.filter.result import FilterResult
from visslam.filter.variants import DEFAULT_VARIANT, VARIANTS

if TYPE_CHECKING:
    from visslam.eval.external_truth import PoseTruth
    from visslam.filter.config import FilterConfig
    from visslam.io.dataset import Dataset

UserOptions = Literal["all", "noise", "none"]
# the evaluation of ``visslam eval --truth`` with its defaults
ALIGNMENT = "se3"
ALPHA = 0.01
CHECKPOINTS = 10


@dataclass(frozen=True)
class Row:
    """One estimator of the benchmark.

    Attributes
    ----------
    name : how ``--rows`` names it
    mode : "predict" or "slam" (``visslam run --mode``), or "batch" (``visslam smooth``)
    overrides : options the row sets, by ``visslam run``'s dests (``variant``, ``landmark_chart``,
        ``fix_extrinsic``); they override the user's and a config file's
    user_options : which of the user's run options apply: "all" (``visslam run``'s), "noise"
        (those ``visslam smooth`` takes: config file, noise, extrinsic fix) or "none"
    command : the equivalent command, for the report
    """

    name: str
    mode: str
    overrides: Mapping[str, str] = field(default_factory=dict)
    user_options: UserOptions = "all"
    command: str = ""


def _ordered(names: Iterable[str], first: str) -> list[str]:
    """``first``, then the others in their order."""
    names = list(names)
    return [first] + [n for n in names if n != first] if first in names else names


def _variant_order() -> list[str]:
    """The default variant, then fej, ekf, then any other (so a new variant gets rows too)."""
    preferred = [v for v in (DEFAULT_VARIANT, "fej", "ekf") if v in VARIANTS]
    return list(dict.fromkeys(preferred + list(VARIANTS)))


def slam_rows() -> tuple[Row, ...]:
    """Every SLAM variant x the landmark charts it declares, the default (``inekf-inverse_depth``) first."""
    return tuple(Row(f"{v}-{c}", "slam", {"variant": v, "landmark_chart": c}, "all",
                     f"visslam run --mode slam --filter {v} --landmark-chart {c}")
                 for v in _variant_order() for c in _ordered(CHARTS, DEFAULT_CHART) if c in VARIANTS[v].charts)


PREDICT = Row("predict", "predict", {}, "all", "visslam run --mode predict")
# the course's filter as a student runs it on the file as given: no fix, default noise and gate,
# every column one landmark
COURSE_EKF = Row("course-ekf", "slam", {"variant": "ekf", "landmark_chart": "cartesian", "fix_extrinsic": "none",
                                        "track_policy": "keep", "velocity_frame": "body", "landmark_init": "immediate"},
                 "none", "visslam run --mode slam --filter ekf --landmark-chart cartesian --fix-extrinsic none "
                 "--track-policy keep --velocity-frame body --landmark-init immediate (none of the other options)")
BATCH = Row("batch", "batch", {}, "noise", "visslam smooth (default solver options)")
ROWS: tuple[Row, ...] = (PREDICT, *slam_rows(), COURSE_EKF, BATCH)
ROW_NAMES: tuple[str, ...] = tuple(r.name for r in ROWS)


def select_rows(text: str | None, batch: bool = True) -> tuple[Row, ...]:
    """The rows named in ``text`` (comma-separated, in that order, repeats dropped), or every row;
    without ``batch`` the batch row is left out.

    Raises
    ------
    ConfigError
        naming ``--rows`` and the unknown (or empty) name, or ``--no-batch`` when ``text`` names the batch.
    """
    by_name = {r.name: r for r in ROWS}
    if text is None:
        return tuple(r for r in ROWS if batch or r is not BATCH)
    names = [n.strip() for n in text.split(",")]
    for n in names:
        if n not in by_name:
            what = f"unknown row {n!r}" if n else f"empty row name in {text!r}"
            raise ConfigError(f"--rows: {what}; rows are {', '.join(ROW_NAMES)}")
    if not batch and BATCH.name in names:
        raise ConfigError(f"--rows names {BATCH.name} and --no-batch leaves it out: drop one")
    return tuple(by_name[n] for n in dict.fromkeys(names))


def row_options(user: Mapping[str, object], row: Row, run_options: Iterable[str],
                noise_options: Iterable[str]) -> dict[str, object]:
    """The options (``visslam run`` dests -> values) a row is run with.

    Parameters
    ----------
    user : the options given (an ``argparse`` namespace's ``vars``)
    row : the row
    run_options : dests of every run option (``add_filter_options``'s)
    noise_options : dests of the options ``visslam smooth`` shares (``add_noise_options``'s)

    Returns
    -------
    ``user`` with the run options the row does not take set to None (not given: defaults,
    or the config file's when the row takes it), then the row's overrides.
    """
    run_options, noise_options = set(run_options), set(noise_options)
    kept = {"all": run_options, "noise": noise_options, "none": set()}[row.user_options]
    out = dict(user)
    out.update({k: None for k in run_options - kept})
    out.update(row.overrides)
    return out


def run_row(row: Row, dataset: Dataset, config: FilterConfig) -> FilterResult:
    """Run a row as ``visslam run --mode MODE`` or ``visslam smooth`` (default solver options) do.

    Parameters
    ----------
    row : the row
    dataset : Dataset, as loaded (the extrinsic fix is the config's, applied by the runner)
    config : FilterConfig built for the row (:func:`row_options`)
    """
    if row.mode == BATCH.mode:
        from visslam.batch.smoother import SmoothOptions, smooth

        return smooth(dataset, config, SmoothOptions())
    from visslam.filter.run import run_filter

    return run_filter(dataset, row.mode, config)


@dataclass(frozen=True)
class RowScore:
    """One row of the table (NaN where a number does not apply).

    Attributes
    ----------
    name, mode : of the row
    variant, landmark_chart : the variant and chart the run reports ("" for predict and batch)
    fix_extrinsic : the extrinsic fix the run applied (its ``info``)
    n_pairs : truth pairs scored
    ate_m, ate_origin_m : position RMSE, se3-aligned and origin-aligned (m)
    rotation_deg, rotation_origin_deg : rotation RMSE, likewise (deg)
    kitti_percent, kitti_deg_per_100m : the KITTI odometry error (NaN below 100 m of truth path)
    kitti_subsequences : its subsequence count
    drift_m, drift_percent : final position error after the origin alignment, and per path length
    nees, nees_lo, nees_hi : worst-checkpoint pose NEES (6 dof) and its Bonferroni interval
    nees_verdict : its verdict ("n/a" without a pose covariance)
    nees_checkpoints : checkpoints tested
    mean_nis : mean NIS of the accepted updates (NaN without updates)
    ms_per_frame : the estimator's own time per frame (the result's ``wall_time_s``)
    run_s : the estimator's own time
    wall_s : the row's whole time: run, extrinsic check and evaluation
    """

    name: str
    mode: str
    variant: str
    landmark_chart: str
    fix_extrinsic: str
    n_pairs: int
    ate_m: float
    ate_origin_m: float
    rotation_deg: float
    rotation_origin_deg: float
    kitti_percent: float
    kitti_deg_per_100m: float
    kitti_subsequences: int
    drift_m: float
    drift_percent: float
    nees: float
    nees_lo: float
    nees_hi: float
    nees_verdict: str
    nees_checkpoints: int
    mean_nis: float
    ms_per_frame: float
    run_s: float
    wall_s: float


def score_row(row: Row, result: FilterResult, ev: TruthEvaluation, wall_s: float) -> RowScore:
    """The numbers of one row from its result and its evaluation."""
    k = ev.kitti
    pose = next((c for c in ev.checks if c.quantity == "pose"), None)
    nan = float("nan")
    slam = result.mode == "slam"
    return RowScore(
        name=row.name, mode=result.mode, variant=result.info.get("filter", "") if slam else "",
        landmark_chart=result.info.get("landmark_chart", "") if slam else "",
        fix_extrinsic=result.info.get("fix_extrinsic", ""), n_pairs=ev.truth.n_pairs,
        ate_m=ev.ate_aligned.position_rmse_m, ate_origin_m=ev.ate.position_rmse_m,
        rotation_deg=ev.ate_aligned.rotation_rmse_deg, rotation_origin_deg=ev.ate.rotation_rmse_deg,
        kitti_percent=k.translation_percent if k.n_subsequences else nan,
        kitti_deg_per_100m=k.rotation_deg_per_100m if k.n_subsequences else nan,
        kitti_subsequences=int(k.n_subsequences), drift_m=ev.drift.error_m, drift_percent=ev.drift.percent,
        nees=pose.anees if pose else nan, nees_lo=pose.lo if pose else nan, nees_hi=pose.hi if pose else nan,
        nees_verdict=pose.verdict if pose else "n/a", nees_checkpoints=int(pose.checkpoints.size) if pose else 0,
        mean_nis=float(np.mean(result.nis)) if result.nis.size else nan,
        ms_per_frame=1e3 * result.wall_time_s / max(result.n_frames, 1), run_s=float(result.wall_time_s),
        wall_s=float(wall_s))


def _num(value: float, significant: int = 3) -> str:
    """``significant`` digits without an exponent (at most 4 decimals; whole numbers from 1000 on),
    '-' where not applicable."""
    if not math.isfinite(value):
        return "-"
    magnitude = math.floor(math.log10(abs(value))) if value else 0
    return f"{value:.{min(max(significant - 1 - magnitude, 0), 4)}f}"


def _nees_cell(s: RowScore) -> str:
    if s.nees_verdict == "n/a" or not math.isfinite(s.nees):
        return "-"
    return f"{_num(s.nees)} {s.nees_verdict}"


TABLE_HEADER = ("row", "ATE se3 (m)", "ATE origin (m)", "rot. se3 / origin (deg)", "KITTI (%)",
                "KITTI (deg/100 m)", "final drift (%)", "pose NEES, worst checkpoint", "mean NIS", "ms/frame",
                "wall (s)")


def format_table(scores: Sequence[RowScore]) -> str:
    """The markdown table of the rows (see :data:`TABLE_HEADER`)."""
    lines = ["| " + " | ".join(TABLE_HEADER) + " |", "|" + "---|" * len(TABLE_HEADER)]
    for s in scores:
        cells = (f"`{s.name}`", _num(s.ate_m), _num(s.ate_origin_m),
                 f"{_num(s.rotation_deg)} / {_num(s.rotation_origin_deg)}", _num(s.kitti_percent),
                 _num(s.kitti_deg_per_100m), _num(s.drift_percent), _nees_cell(s), _num(s.mean_nis),
                 _num(s.ms_per_frame), _num(s.wall_s))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def nees_intervals(scores: Sequence[RowScore]) -> str:
    """One line: the pose NEES intervals the rows were tested against."""
    groups: dict[tuple[str, int], list[str]] = {}
    for s in scores:
        if s.nees_verdict != "n/a":
            groups.setdefault((f"[{s.nees_lo:.2f}, {s.nees_hi:.2f}]", s.nees_checkpoints), []).append(s.name)
    if not groups:
        return "pose NEES: no row has a pose covariance"
    parts = [f"{iv} at {k} checkpoints ({', '.join(names) if len(groups) > 1 else 'every row with a covariance'})"
             for (iv, k), names in groups.items()]
    return (f"pose NEES (6 dof, single run) at the worst checkpoint against its {100 * (1 - ALPHA):g} % "
            f"Bonferroni interval: {'; '.join(parts)}")


CSV_FIELDS: tuple[str, ...] = tuple(RowScore.__dataclass_fields__)


def format_csv(scores: Sequence[RowScore]) -> str:
    """The numbers at full precision, one line per row (floats as ``repr``; ``nan`` where not applicable)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(CSV_FIELDS)
    for s in scores:
        writer.writerow([getattr(s, f) for f in CSV_FIELDS])
    return buf.getvalue()


def topview_tracks(evaluations: Sequence[TruthEvaluation]) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """Positions for a top view: the truth and each run, se3-aligned as for the ATE.

    Each evaluation carries the truth re-anchored at its own first pose; rows with another
    extrinsic (camera truth) differ from the first by a rigid motion, so each row is moved by
    ``B = gt_ref_0 gt_0^-1`` into the first evaluation's frame, which leaves its errors unchanged.

    Parameters
    ----------
    evaluations : one per row, of the same pairs

    Returns
    -------
    truth_xyz : (K, 3) the first evaluation's re-anchored truth
    rows_xyz : list of (K, 3), each estimate after its se3 alignment (``ate_aligned.align_T``),
        at distance ``ate_aligned.position_error_m`` from ``truth_xyz``
    """
    if not evaluations:
        return np.zeros((0, 3)), []
    ref = evaluations[0].gt_world_T_body
    rows = []
    for ev in evaluations:
        B = ref[0] @ se3.inverse(ev.gt_world_T_body[0])  # row's anchored world -> the reference's
        p = apply_alignment(ev.ate_aligned.align_T, ev.est_world_T_body)[:, :3, 3]
        rows.append(p @ B[:3, :3].T + B[:3, 3])
    return ref[:, :3, 3].copy(), rows


def machine_lines(load_before: tuple[float, float, float], load_after: tuple[float, float, float],
                  extra_versions: Mapping[str, str] | None = None) -> list[str]:
    """Where and when the benchmark ran: cores, load average, versions, date."""
    import scipy

    from visslam import __version__

    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    versions = {"python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
                "visslam": __version__, **(extra_versions or {})}
    return [f"machine: {platform.node()}, {platform.machine()}, {os.cpu_count()} cores ({usable} usable)",
            "load average (1, 5, 15 min): before " + ", ".join(f"{x:.2f}" for x in load_before)
            + "; after " + ", ".join(f"{x:.2f}" for x in load_after),
            "versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()),
            f"date: {datetime.now().astimezone().isoformat(timespec='seconds')}"]


def legend_label(s: RowScore) -> str:
    """A row's label in the top view: its name and ATE."""
    return f"{s.name} (ATE {_num(s.ate_m)} m)"


def row_lines(rows: Sequence[Row], scores: Sequence[RowScore], results: Sequence[FilterResult]) -> list[str]:
    """How each row was run: the equivalent command, the extrinsic fix and the noise used."""
    out = []
    for row, s, r in zip(rows, scores, results):
        out.append(f"- `{row.name}`: `{row.command}`" + (" + the run options given" if row.user_options == "all"
                                                        else " + the noise options given" if row.user_options == "noise"
                                                        else "")
                   + f"; extrinsic {s.fix_extrinsic or '-'}; noise {r.info.get('noise', '-')}")
    return out


def benchmark_markdown(title: str, command_line: str, table: str, notes: Sequence[str], rows: Sequence[str],
                       machine: Sequence[str]) -> str:
    """``benchmark.md``: the table, the command line, the notes, each row's command, the machine."""
    return "\n".join([f"# {title}", "", "```", command_line, "```", "", table, "", *notes, "",
                      "Rows:", "", *rows, "", "Machine:", "", *(f"- {m}" for m in machine)]) + "\n"


def run_rows(rows: Sequence[Row], configs: Sequence[FilterConfig], dataset: Dataset, truth: PoseTruth,
             truth_covariance: NDArray | None = None, on_row=None
             ) -> tuple[list[FilterResult], list[TruthEvaluation], list[RowScore]]:
    """Run and score every row on one file (what ``visslam benchmark`` does between its checks and its outputs).

    Parameters
    ----------
    rows, configs : the rows and the FilterConfig of each (same length)
    dataset : the file
    truth : its truth poses paired with its frames
    truth_covariance : (6, 6) the truth's own covariance, or None
    on_row : called with each row's RowScore as it is done (progress), or None

    Returns
    -------
    results, evaluations, scores : one per row, in order
    """
    import time

    results, evaluations, scores = [], [], []
    for row, config in zip(rows, configs):
        t0 = time.perf_counter()
        result = run_row(row, dataset, config)
        ev = evaluate_row(result, truth, truth_covariance)
        score = score_row(row, result, ev, time.perf_counter() - t0)
        results.append(result)
        evaluations.append(ev)
        scores.append(score)
        if on_row is not None:
            on_row(score)
    return results, evaluations, scores


def evaluate_row(result: FilterResult, truth: PoseTruth, truth_covariance: NDArray | None = None) -> TruthEvaluation:
    """Score a row as ``visslam eval RUN --truth POSES`` does with its defaults (the external-truth path).

    Parameters
    ----------
    result : the row's run
    truth : PoseTruth, from :func:`visslam.eval.external_truth.pair_truth`
    truth_covariance : (6, 6) the truth's own covariance (``--truth-sigma``), or None
    """
    from visslam.eval.external_truth import evaluate_against_poses

    return evaluate_against_poses(result, truth, alpha=ALPHA, alignment=ALIGNMENT, checkpoint_count=CHECKPOINTS,
                                  truth_covariance=truth_covariance)
