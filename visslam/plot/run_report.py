"""The PNG set of ``visslam eval``: pose errors, NEES, NIS histogram, landmark ellipses."""

from __future__ import annotations

from pathlib import Path

from visslam.eval.external_truth import TruthEvaluation
from visslam.eval.run_eval import POSE_DOF, RunEvaluation, gate_probability
from visslam.filter.result import FilterResult
from visslam.io.dataset import GroundTruth
from visslam.plot.consistency import nees_figure, nis_figure
from visslam.plot.landmark_errors import landmark_error_figure
from visslam.plot.pose_errors import pose_error_figure
from visslam.plot.save import save_png

POSE_ERRORS, NEES, NIS, LANDMARK_ERRORS = "pose_errors.png", "nees.png", "nis.png", "landmark_errors.png"
PLOT_NAMES = (POSE_ERRORS, NEES, NIS, LANDMARK_ERRORS)  # what eval writes beside a run


def _label(result: FilterResult) -> str:
    """The figures' title: the mode, or "external estimate" for another filter's file."""
    return "external estimate" if result.info.get("filter") == "external" else result.mode


def write_run_plots(result: FilterResult, truth: GroundTruth, ev: RunEvaluation, out_dir: Path,
                    alpha: float = 0.01) -> list[Path]:
    """Write the figures of one evaluated run into ``out_dir``; returns the paths written."""
    out_dir = Path(out_dir)
    written: list[Path] = []
    title = f"{_label(result)} ({result.n_frames} frames)"
    if ev.pose_nees or ev.no_covariance:  # an external run without covariance: errors, no bands
        written.append(save_png(pose_error_figure(result.timestamps_s, result.world_T_imu, truth.world_T_imu,
                                                  result.pose_covariance, title), out_dir / POSE_ERRORS))
    if ev.pose_nees:
        fig = nees_figure(result.timestamps_s, {b: (v, POSE_DOF[b]) for b, v in ev.pose_nees.items()}, alpha, title)
        written.append(save_png(fig, out_dir / NEES))
    if result.nis.size:
        written.append(save_png(nis_figure(result.nis, 4, gate_probability(result), title), out_dir / NIS))
    if result.landmark_initialized.any():
        fig = landmark_error_figure(result.m_world, result.landmark_covariance, result.landmark_initialized,
                                    result.world_T_imu, truth.m_world, truth.world_T_imu, title)
        written.append(save_png(fig, out_dir / LANDMARK_ERRORS))
    return written


def write_truth_plots(result: FilterResult, ev: TruthEvaluation, out_dir: Path, alpha: float = 0.01) -> list[Path]:
    """The figures of a run evaluated against external truth poses (pose errors and NEES of the
    compared frame at the paired frames, NIS; no landmark figure: no landmark truth)."""
    out_dir = Path(out_dir)
    written: list[Path] = []
    title = f"{_label(result)} ({ev.truth.n_pairs} frames with truth, {ev.truth.body} poses)"
    if ev.pose_nees or ev.no_covariance:
        written.append(save_png(pose_error_figure(ev.timestamps_s, ev.est_world_T_body, ev.gt_world_T_body,
                                                  ev.pose_covariance, title), out_dir / POSE_ERRORS))
    if ev.pose_nees:
        fig = nees_figure(ev.timestamps_s, {b: (v, POSE_DOF[b]) for b, v in ev.pose_nees.items()}, alpha, title)
        written.append(save_png(fig, out_dir / NEES))
    if result.nis.size:
        written.append(save_png(nis_figure(result.nis, 4, gate_probability(result), title), out_dir / NIS))
    return written
