"""The sim-to-real check: the benchmark's rows on a real file (against its truth) and on its
synthetic twin (against the twin's own truth), side by side.

A twin is good for choosing estimators when the rows score alike on both: each row's ATE and
final drift ratio real / twin within [RATIO_LO, RATIO_HI], and the rows ranked (by ATE) in the
same order (Kendall's tau, and whether the order is exactly the same). The rows are run by
:func:`visslam.eval.benchmark.run_rows` (the loop of ``visslam benchmark``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.stats import kendalltau

from visslam.eval.benchmark import RowScore
from visslam.eval.external_truth import PoseTruth
from visslam.io.dataset import Dataset

RATIO_LO, RATIO_HI = 0.67, 1.5  # a row's real / twin ratio counts as agreeing within these


def twin_truth(dataset: Dataset) -> PoseTruth:
    """A generated file's own truth as truth poses of the IMU, paired frame by frame."""
    n = dataset.n_frames
    return PoseTruth(np.arange(n, dtype=np.int64), np.asarray(dataset.ground_truth.world_T_imu), "imu",
                     "by frame (the twin's own truth)", n, n)


def as_real(dataset: Dataset) -> Dataset:
    """A generated file as the estimators see a real one: no truth and no noise parameters (so
    the rows run with the defaults a real file gets, never with the twin's true noise)."""
    return replace(dataset, ground_truth=None, noise=None, scenario_toml=None, seed=None)


@dataclass(frozen=True)
class SimRow:
    """One row of the check.

    Attributes
    ----------
    name : the benchmark row
    ate_real_m, ate_twin_m : ATE se3 on the real file, and the mean over the twin's seeds
    ate_twin_sd_m : its spread over the seeds (0 for one seed)
    drift_real_percent, drift_twin_percent : final drift in % of the path, likewise
    """

    name: str
    ate_real_m: float
    ate_twin_m: float
    ate_twin_sd_m: float
    drift_real_percent: float
    drift_twin_percent: float

    @property
    def ate_ratio(self) -> float:
        return _ratio(self.ate_real_m, self.ate_twin_m)

    @property
    def drift_ratio(self) -> float:
        return _ratio(self.drift_real_percent, self.drift_twin_percent)

    @property
    def agrees(self) -> bool:
        return within(self.ate_ratio) and within(self.drift_ratio)


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 and math.isfinite(a) and math.isfinite(b) else float("nan")


def within(ratio: float) -> bool:
    """The ratio real / twin lies in [RATIO_LO, RATIO_HI]."""
    return bool(math.isfinite(ratio) and RATIO_LO <= ratio <= RATIO_HI)


def combine(real: Sequence[RowScore], twins: Sequence[Sequence[RowScore]]) -> list[SimRow]:
    """The rows of the check from the real scores and one score list per twin seed (same rows)."""
    out = []
    for i, r in enumerate(real):
        ate = np.array([t[i].ate_m for t in twins])
        drift = np.array([t[i].drift_percent for t in twins])
        out.append(SimRow(r.name, r.ate_m, float(np.mean(ate)), float(np.std(ate)), r.drift_percent,
                          float(np.mean(drift))))
    return out


@dataclass(frozen=True)
class Ranking:
    """The rows ordered by ATE on each file and how far the orders agree."""

    real: tuple[str, ...]
    twin: tuple[str, ...]
    tau: float

    @property
    def same_order(self) -> bool:
        return self.real == self.twin


def ranking(rows: Sequence[SimRow]) -> Ranking:
    """Best first by ATE on each; Kendall's tau between the two ATE columns (NaN below 2 rows)."""
    real = tuple(r.name for r in sorted(rows, key=lambda r: r.ate_real_m))
    twin = tuple(r.name for r in sorted(rows, key=lambda r: r.ate_twin_m))
    tau = float(kendalltau([r.ate_real_m for r in rows], [r.ate_twin_m for r in rows]).statistic) \
        if len(rows) >= 2 else float("nan")
    return Ranking(real, twin, tau)


def _n(v: float, digits: int = 2) -> str:
    return f"{v:.{digits}f}" if math.isfinite(v) else "-"


def format_table(rows: Sequence[SimRow], n_seeds: int) -> str:
    """The markdown table: ATE and drift real vs twin, their ratios and whether each is within bounds."""
    sd = " (+- sd)" if n_seeds > 1 else ""
    head = ("row", "ATE real (m)", f"ATE twin (m){sd}", "ratio", "drift real (%)", "drift twin (%)", "ratio",
            f"within [{RATIO_LO}, {RATIO_HI}]")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        twin = _n(r.ate_twin_m) + (f" +- {_n(r.ate_twin_sd_m)}" if n_seeds > 1 else "")
        ok = "yes" if r.agrees else ("ATE " if not within(r.ate_ratio) else "") + (
            "drift " if not within(r.drift_ratio) else "") + "off"
        lines.append("| " + " | ".join((f"`{r.name}`", _n(r.ate_real_m), twin, _n(r.ate_ratio), _n(r.drift_real_percent),
                                        _n(r.drift_twin_percent), _n(r.drift_ratio), ok)) + " |")
    return "\n".join(lines)


def format_ranking(rk: Ranking) -> list[str]:
    return [f"ranking by ATE, real: {' < '.join(rk.real)}",
            f"ranking by ATE, twin: {' < '.join(rk.twin)}",
            f"Kendall tau {_n(rk.tau)}; same order: {'yes' if rk.same_order else 'no'}"]


def verdict(rows: Sequence[SimRow], rk: Ranking) -> str:
    """One line: does the twin stand in for the real file?"""
    n_ok = sum(r.agrees for r in rows)
    good = n_ok == len(rows) and rk.same_order
    return (f"sim-to-real: {n_ok} of {len(rows)} rows within [{RATIO_LO}, {RATIO_HI}] (ATE and drift); ranking "
            f"{'the same' if rk.same_order else 'differs'} (tau {_n(rk.tau)}): "
            + ("the twin stands in for the file" if good else "the twin does NOT stand in for the file"))


def format_csv(rows: Sequence[SimRow]) -> str:
    lines = ["row,ate_real_m,ate_twin_m,ate_twin_sd_m,ate_ratio,drift_real_percent,drift_twin_percent,drift_ratio,agrees"]
    for r in rows:
        lines.append(",".join([r.name, *(repr(float(x)) for x in (r.ate_real_m, r.ate_twin_m, r.ate_twin_sd_m,
                                                                  r.ate_ratio, r.drift_real_percent,
                                                                  r.drift_twin_percent, r.drift_ratio)),
                               str(r.agrees).lower()]))
    return "\n".join(lines) + "\n"
