"""The course dataset written by ``visslam track``: the input file with its features replaced.

Carried over unchanged (restricted to the tracked frames): time stamps, IMU velocities, ``K``,
``b``, the extrinsic (in the input's format, A or B), the true poses and twists and IMU biases
of a generated file, its IMU noise sigmas, scenario text and seed.

Not carried over, because they belong to the input's columns: ``gt_landmarks`` and
``gt_outlier`` (and the generator's pixel noise and outlier fraction). When the image folder
has rendered depth maps they are recomputed for the new columns (:mod:`visslam.frontend.truth`);
without depth maps the ground truth is dropped as a whole, since a course file's ground truth
always has landmarks (and ``visslam eval`` needs them).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from visslam.filter.noise import DEFAULT_SIGMA_PIXEL
from visslam.io.dataset import Dataset, NoiseParams, Observations, frozen_array


@dataclass(frozen=True)
class TrackedTruth:
    """Ground truth of the new columns (from depth maps).

    Attributes
    ----------
    m_world : (M, 3) true landmark positions
    outlier : (P,) bool, aligned with the observations
    sigma_pixel : (4,) robust spread of the inliers' pixel errors (px), or None
    """

    m_world: np.ndarray
    outlier: np.ndarray
    sigma_pixel: np.ndarray | None


def slice_frames(dataset: Dataset, frames: range) -> Dataset:
    """``dataset`` restricted to ``frames`` (a contiguous range), observations emptied."""
    s = slice(frames.start, frames.stop)
    gt = dataset.ground_truth
    if gt is not None:
        def cut(a):
            return None if a is None else frozen_array(a[s])

        gt = replace(gt, world_T_imu=cut(gt.world_T_imu), linear_velocity_imu=cut(gt.linear_velocity_imu),
                     angular_velocity_imu=cut(gt.angular_velocity_imu), bias_linear_velocity=cut(gt.bias_linear_velocity),
                     bias_angular_velocity=cut(gt.bias_angular_velocity),
                     m_world=frozen_array(np.zeros((0, 3))), outlier=frozen_array(np.zeros(0, bool), np.bool_),
                     z_px=None, jumped=None)  # per-observation truth belongs to the old columns
    n = len(frames)
    empty = Observations.from_arrays(np.zeros(0), np.zeros(0), np.zeros((0, 4)), n, 0)
    return replace(dataset, timestamps_s=frozen_array(dataset.timestamps_s[s]),
                   linear_velocity_imu=frozen_array(dataset.linear_velocity_imu[s]),
                   angular_velocity_imu=frozen_array(dataset.angular_velocity_imu[s]),
                   observations=empty, ground_truth=gt)


def tracked_dataset(dataset: Dataset, frames: range, observations: Observations,
                    truth: TrackedTruth | None) -> tuple[Dataset, list[str]]:
    """The output dataset and notes (lines) saying what was carried over, recomputed or dropped.

    Parameters
    ----------
    dataset : the input dataset
    frames : the input's frames that were tracked (output frame ``i`` is input frame ``frames[i]``)
    observations : the front end's observations of ``len(frames)`` frames
    truth : ground truth of the new columns from depth maps, or None
    """
    out = slice_frames(dataset, frames)
    notes = []
    if len(frames) != dataset.n_frames:
        notes.append(f"frames {frames.start}..{frames.stop - 1} of {dataset.n_frames} written "
                     f"(output frame 0 is input frame {frames.start})")
    gt = out.ground_truth
    if gt is not None and truth is not None:
        gt = replace(gt, m_world=frozen_array(truth.m_world), outlier=frozen_array(truth.outlier, np.bool_))
        notes.append("ground truth: poses and twists carried over; gt_landmarks and gt_outlier recomputed for the "
                     "new columns from the depth maps")
    elif gt is not None:
        gt = None
        notes.append("ground truth dropped: its gt_landmarks / gt_outlier belong to the old columns and the image "
                     "folder has no depth maps to recompute them (the input file keeps the true poses)")
    noise = out.noise
    if noise is not None:
        if truth is not None and truth.sigma_pixel is not None:
            sigma, frac = truth.sigma_pixel, float(np.mean(truth.outlier)) if truth.outlier.size else 0.0
            notes.append(f"noise_sigma_pixel {', '.join(f'{x:.3g}' for x in sigma)} px measured against the depth "
                         f"ground truth (inliers); outlier fraction {frac:.4f}")
        else:
            sigma, frac = np.full(4, DEFAULT_SIGMA_PIXEL), 0.0
            notes.append(f"noise_sigma_pixel set to the filter's default {DEFAULT_SIGMA_PIXEL:g} px for front-end "
                         "tracks (the generator's applied to the old columns); outlier fraction unknown, written 0")
        noise = NoiseParams(sigma_linear_velocity=noise.sigma_linear_velocity,
                            sigma_angular_velocity=noise.sigma_angular_velocity,
                            sigma_pixel=frozen_array(sigma), outlier_fraction=frac)
    return replace(out, observations=observations, ground_truth=gt, noise=noise, path=None), notes
