"""Calibration errors: the rig a file stores drawn around the true one (as OpenVINS' simulator
perturbs its calibration), while the observations come from the true rig.

Each error is Gaussian and independent: ``fx, fy`` with ``calibration_sigma_focal_px``, ``cx, cy``
with ``calibration_sigma_principal_px``, the baseline with ``calibration_sigma_baseline_m``; the
extrinsic ``imu_T_cam = [R, p]`` becomes ``[exp(xi^) R, p + eta]`` with ``xi ~ N(0, s_R^2 I)`` (a
small rotation in the IMU frame, rad) and ``eta ~ N(0, s_p^2 I)`` (m). The 11 numbers are drawn
in that order whatever the sigmas, so a zero sigma leaves its own value and no other draw changes.
"""

from __future__ import annotations

import numpy as np

from simgen.scenario import CameraConfig
from visslam.core import so3
from visslam.core.stereo import StereoCamera
from visslam.io.dataset import frozen_array


def perturbs(cfg: CameraConfig) -> bool:
    """Whether the scenario asks for any calibration error."""
    return any(s > 0 for s in (cfg.calibration_sigma_focal_px, cfg.calibration_sigma_principal_px,
                               cfg.calibration_sigma_baseline_m, cfg.calibration_sigma_rotation_rad,
                               cfg.calibration_sigma_translation_m))


def perturbed_camera(camera: StereoCamera, cfg: CameraConfig, rng: np.random.Generator) -> StereoCamera:
    """The stored rig: ``camera`` (the true one) with the scenario's calibration errors drawn from ``rng``."""
    n = rng.standard_normal(11)
    K = np.array(camera.K)
    K[0, 0] += cfg.calibration_sigma_focal_px * n[0]
    K[1, 1] += cfg.calibration_sigma_focal_px * n[1]
    K[0, 2] += cfg.calibration_sigma_principal_px * n[2]
    K[1, 2] += cfg.calibration_sigma_principal_px * n[3]
    baseline = float(camera.baseline_m) + cfg.calibration_sigma_baseline_m * n[4]
    X = np.array(camera.imu_T_cam)
    X[:3, :3] = so3.exp(cfg.calibration_sigma_rotation_rad * n[5:8]) @ X[:3, :3]  # exp(xi^) R
    X[:3, 3] += cfg.calibration_sigma_translation_m * n[8:11]
    return StereoCamera(K=frozen_array(K), baseline_m=baseline, imu_T_cam=frozen_array(X))
