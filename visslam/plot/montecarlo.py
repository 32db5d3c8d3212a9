"""Figures of a Monte Carlo study: ANEES over time with chi-square bands, pooled NIS histogram."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from visslam.eval.montecarlo import POSE_BLOCKS, MonteCarloResult
from visslam.eval.run_eval import POSE_DOF
from visslam.plot.consistency import nees_figure, nis_figure
from visslam.plot.save import save_png


def write_montecarlo_plots(mc: MonteCarloResult, out_dir: Path, alpha: float = 0.01) -> list[Path]:
    """``anees.png`` (pose blocks, when the mode estimates poses) and ``nis.png``; returns paths."""
    out_dir = Path(out_dir)
    stem = f"{Path(mc.scenario).stem}_{mc.mode}_{mc.n_runs}runs"
    title = f"{Path(mc.scenario).name}: {mc.mode}, {mc.n_runs} runs"
    written = []
    if np.isfinite(mc.pose_nees).any():
        series = {b: (mc.pose_nees[:, i, :], POSE_DOF[b]) for i, b in enumerate(POSE_BLOCKS)}
        written.append(save_png(nees_figure(mc.timestamps_s, series, alpha, title), out_dir / f"{stem}_anees.png"))
    if mc.nis.size:
        written.append(save_png(nis_figure(mc.nis, 4, mc.gate_probability, title), out_dir / f"{stem}_nis.png"))
    return written
