"""Run a filter mode over a whole dataset and collect a :class:`FilterResult`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from visslam.diagnostics.fixes import flip_extrinsic, invert_translation
from visslam.errors import ConfigError, DatasetError, FilterError
from visslam.filter.config import EXTRINSIC_FIXES, FilterConfig
from visslam.filter.mapping import MappingFilter
from visslam.filter.msckf import options as msckf_options
from visslam.filter.predict import dead_reckoning, predict_covariances
from visslam.filter.result import MODES, FilterResult
from visslam.filter.slam import SlamFilter
from visslam.filter.threads import single_threaded_blas
from visslam.io.dataset import Dataset

Progress = Callable[[int, int], None]  # called with (frames done, total)


def resolve_extrinsic(dataset: Dataset, fix: str) -> tuple[Dataset, str]:
    """Apply ``fix`` (one of :data:`EXTRINSIC_FIXES`) and return the dataset and a description.

    "flip" is the mirrored-rotation fix (``imu_T_cam = diag(1, -1, -1, 1) @ imu_T_cam``),
    "invert-translation" replaces the stored extrinsic's translation by ``-R t`` (cam_T_imu in
    format A, imu_T_cam in B), "flip+invert-translation" does both in that order. "auto" runs
    the doctor's two extrinsic checks (:mod:`visslam.diagnostics.extrinsic`, then
    :mod:`visslam.diagnostics.translation` on the rotation-corrected extrinsic) and applies what
    they find: flip when mirrored, invert when the translation is inverted.
    """
    if fix == "none":
        return dataset, "none"
    if fix == "flip":
        return flip_extrinsic(dataset), "flip"
    if fix == "invert-translation":
        return invert_translation(dataset), "invert-translation"
    if fix == "flip+invert-translation":
        return invert_translation(flip_extrinsic(dataset)), "flip+invert-translation"
    if fix == "auto":
        from visslam.diagnostics import extrinsic, translation

        rot = extrinsic.diagnose(dataset)
        if rot.verdict == "mirrored":
            dataset, rot_info = flip_extrinsic(dataset), f"rotation flipped (doctor: mirrored, slope {rot.slope:+.2f})"
        else:
            rot_info = f"rotation unchanged (doctor: {rot.verdict}, slope {rot.slope:+.2f})"
        tr = translation.diagnose(dataset)
        chi2 = f"chi2 given {tr.chi2_given:.1f}, inverse {tr.chi2_inverted:.1f}, limit {tr.limit:.1f}"
        if tr.verdict == "inverted":
            dataset, tr_info = invert_translation(dataset), f"translation inverted (doctor: inverted, {chi2})"
        else:
            tr_info = f"translation unchanged (doctor: {tr.verdict}, {chi2})"
        return dataset, f"auto: {rot_info}; {tr_info}"
    raise ConfigError(f"fix_extrinsic must be one of {', '.join(EXTRINSIC_FIXES)}, got {fix!r}")


def resolve_velocity_frame(dataset: Dataset, choice: str) -> tuple[str, str]:
    """The velocity frame to run with ("body" or "level") for ``choice`` ("body", "level",
    "auto"), and a description for the results' info.

    "auto" runs the velocity-frame doctor (:mod:`visslam.diagnostics.velocity_frame`) and takes
    its verdict; an inconclusive one falls back to "body", the files' documented convention.
    """
    if choice in ("body", "level"):
        return choice, choice
    if choice == "auto":
        from visslam.diagnostics.velocity_frame import diagnose

        report = diagnose(dataset)
        frame = "level" if report.verdict == "level" else "body"
        return frame, f"auto: {frame} (doctor: {report.summary()})"
    raise ConfigError(f"velocity_frame must be one of auto, body, level, got {choice!r}")


def initial_pose(dataset: Dataset) -> NDArray[np.float64]:
    """The first pose defines the world frame: ground truth's first pose when present, else identity."""
    if dataset.ground_truth is not None:
        return np.array(dataset.ground_truth.world_T_imu[0], dtype=float)
    return np.eye(4)


def run_filter(dataset: Dataset, mode: str, config: FilterConfig, progress: Progress | None = None) -> FilterResult:
    """Run ``mode`` ("predict", "mapping" or "slam") over every frame and feature.

    Parameters
    ----------
    dataset : Dataset
    mode : one of :data:`visslam.filter.result.MODES`
    config : FilterConfig (noise, gate, extrinsic fix, mapping pose source)
    progress : optional callback ``progress(done, total)``

    Returns
    -------
    FilterResult
        ``wall_time_s`` and ``frame_time_s`` time the filter alone; the extrinsic check of
        ``fix_extrinsic="auto"`` is timed in ``info["fix_extrinsic_s"]``, the velocity-frame check
        of ``velocity_frame="auto"`` in ``info["velocity_frame_s"]``; ``info["velocity_frame"]``
        says which frame was used and why.
    """
    if mode not in MODES:
        raise ConfigError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if mode == "mapping" and config.poses == "truth" and dataset.ground_truth is None:
        raise DatasetError(dataset.path or "<dataset>", "gt_world_T_imu", "mapping with --poses truth needs ground truth")
    t_fix = time.perf_counter()
    dataset, fix_info = resolve_extrinsic(dataset, config.fix_extrinsic)
    t_frame = time.perf_counter()
    frame, frame_info = resolve_velocity_frame(dataset, config.velocity_frame)
    config = replace(config, velocity_frame=frame)
    t_start = time.perf_counter()  # the filter's own time: the checks are reported apart
    N, M = dataset.n_frames, dataset.n_landmarks
    twists, tau = dataset.twists_imu, dataset.tau_s
    mu0 = initial_pose(dataset)
    frame_time = np.zeros(N)
    info = {"noise": config.noise.describe(), "fix_extrinsic": fix_info,
            "gate_probability": f"{config.gate_probability:g}", "min_disparity_px": f"{config.min_disparity_px:g}",
            "initial_pose": "ground truth frame 0" if dataset.ground_truth is not None else "identity",
            "filter": config.variant, "covariance_update": config.covariance_update,
            "landmark_chart": config.landmark_chart, **msckf_options.options_info(config),
            "fix_extrinsic_s": f"{t_frame - t_fix:.3f}",
            "velocity_frame": frame_info, "velocity_frame_used": frame,
            "velocity_frame_s": f"{t_start - t_frame:.3f}"}
    if config.observation_jacobians is not None:  # a model passed in from code: say which
        info["observation_jacobians"] = getattr(config.observation_jacobians, "__qualname__",
                                                type(config.observation_jacobians).__qualname__)

    if mode == "predict" or (mode == "mapping" and config.poses == "deadreckoning"):
        poses = dead_reckoning(mu0, twists, tau, frame)
    if mode == "predict":
        W = np.stack([config.noise.process_noise(t) for t in tau])
        cov = predict_covariances(config.initial_pose_sigma**2 * np.eye(6), twists, tau, W, frame, poses)
        frame_time[:] = (time.perf_counter() - t_start) / N
        check_finite(poses, cov, dataset)
        if progress:
            progress(N, N)
        nan3 = np.full((M, 3), np.nan)
        return FilterResult(
            mode=mode, timestamps_s=dataset.timestamps_s.copy(), world_T_imu=poses, pose_covariance=cov,
            m_world=nan3, landmark_covariance=np.full((M, 3, 3), np.nan), landmark_initialized=np.zeros(M, bool),
            n_updates=np.zeros(N, np.int64), n_rejected=np.zeros(N, np.int64), n_skipped=np.zeros(N, np.int64),
            n_initialized=np.zeros(N, np.int64), nis=np.zeros(0), nis_frame=np.zeros(0, np.int64),
            nis_landmark=np.zeros(0, np.int64), frame_time_s=frame_time,
            wall_time_s=time.perf_counter() - t_start, info=info, imu_T_cam=dataset.camera.imu_T_cam.copy())

    if mode == "mapping":
        if config.poses == "truth":
            poses = np.array(dataset.ground_truth.world_T_imu, dtype=float)
        info["poses"] = config.poses
        flt: MappingFilter | SlamFilter = MappingFilter(dataset, config, poses)
        pose_cov = np.zeros((N, 6, 6))
    else:
        flt = SlamFilter(dataset, config, mu0)
        poses = np.empty((N, 4, 4))
        pose_cov = np.empty((N, 6, 6))
    every = max(1, N // 100)
    with single_threaded_blas():
        _loop(flt, mode, poses, pose_cov, frame_time, progress, every)
    flt.finish()
    if mode == "slam":
        info["track_policy"] = flt.track_policy.describe()
        info["landmark_init"] = flt.landmark_init.describe()
        if config.robust != "none":
            info["robust"] = {"huber": f"huber (k = {config.huber_k:g})",
                              "student-t": f"student-t (nu = {config.student_nu:g})"}[config.robust]
        if config.observation_noise != "constant":
            info["observation_noise"] = ("age: V + a diag(s^2), s = "
                                         + "/".join(f"{x:g}" for x in config.age_step_px) + " px per frame")
    check_finite(poses, pose_cov, dataset)
    nis, nis_frame, nis_landmark = flt.counts.nis_arrays()
    c = flt.counts
    return FilterResult(
        mode=mode, timestamps_s=dataset.timestamps_s.copy(), world_T_imu=poses, pose_covariance=pose_cov,
        m_world=flt.m_world, landmark_covariance=flt.landmark_covariance, landmark_initialized=flt.initialized.copy(),
        n_updates=c.n_updates, n_rejected=c.n_rejected, n_skipped=c.n_skipped, n_initialized=c.n_initialized,
        nis=nis, nis_frame=nis_frame, nis_landmark=nis_landmark, frame_time_s=frame_time,
        wall_time_s=time.perf_counter() - t_start, info=info, imu_T_cam=dataset.camera.imu_T_cam.copy(),
        **({} if mode != "slam" else dict(landmark_chart_coordinates=flt.landmark_chart_coordinates,
                                          landmark_chart_covariance=flt.landmark_chart_covariance,
                                          landmark_anchors=flt.landmark_anchors,
                                          landmark_init_frame=flt.init_frame, n_split=c.n_split)))


def check_finite(poses: NDArray, pose_cov: NDArray, dataset: Dataset) -> None:
    """Refuse a run whose poses or pose covariances are not finite (never hand out NaN).

    Raises
    ------
    FilterError
        naming the dataset and the first frame that went non-finite.
    """
    bad = ~(np.all(np.isfinite(poses), axis=(1, 2)) & np.all(np.isfinite(pose_cov), axis=(1, 2)))
    if np.any(bad):
        k = int(np.argmax(bad))
        raise FilterError(f"{dataset.path or '<dataset>'}: the estimate is not finite from frame {k} on "
                          "(an input or option far out of range: velocities, time stamps, calibration or noise)")


def _loop(flt: MappingFilter | SlamFilter, mode: str, poses: NDArray, pose_cov: NDArray,
          frame_time: NDArray, progress: Progress | None, every: int) -> None:
    N = frame_time.shape[0]
    for k in range(N):
        t0 = time.perf_counter()
        flt.step(k)
        if mode == "slam":
            poses[k] = flt.state.world_T_imu
            pose_cov[k] = flt.pose_covariance()
        frame_time[k] = time.perf_counter() - t0
        if progress and (k % every == 0 or k == N - 1):
            progress(k + 1, N)
