"""The doctor's extrinsic fixes as dataset transformations (what ``--fix-extrinsic`` applies)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from visslam.core.stereo import StereoCamera
from visslam.diagnostics.translation import inverted_translation
from visslam.io.dataset import Dataset

# Rotation by pi about the IMU x axis: maps a y-right/z-down body frame to y-left/z-up.
FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


def flip_extrinsic(dataset: Dataset) -> Dataset:
    """The dataset with ``imu_T_cam = diag(1, -1, -1, 1) @ imu_T_cam`` (the mirrored-rotation fix)."""
    cam = dataset.camera
    return replace(dataset, camera=StereoCamera(cam.K, cam.baseline_m, FLIP @ cam.imu_T_cam))


def invert_translation(dataset: Dataset) -> Dataset:
    """The dataset with the stored extrinsic's translation replaced by ``-R t`` (the inverted-translation
    fix, on ``cam_T_imu`` for format A and ``imu_T_cam`` for B; see
    :func:`visslam.diagnostics.translation.inverted_translation`)."""
    cam = dataset.camera
    return replace(dataset, camera=StereoCamera(cam.K, cam.baseline_m,
                                                inverted_translation(cam.imu_T_cam, dataset.format)))
