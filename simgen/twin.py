"""``simgen twin``: a scenario whose generated file resembles a given (real) one.

Each measured property maps to one scenario section, built as that section's config dataclass
and written generically (:mod:`simgen.scenario_text`):

- ``[trajectory]``: kind ``poses``, one row per frame with the file's own time stamps (its dt
  pattern) and the trusted IMU poses: the truth when given (camera poses carried to the IMU by
  the extrinsic after the doctor's fixes), frames without truth and files without truth from dead
  reckoning of the file's twists (the seed motion model ``T <- T exp(tau u^)``, twists smoothed
  first so the white noise is not driven twice). The world is the IMU at frame 0 (z up).
- ``[camera]``: K, baseline and the extrinsic as the file stores them: the true extrinsic (after the
  doctor's fixes) plus the quirk options the doctor found (``mirror_stored_extrinsic``,
  ``invert_stored_translation``); image size from the observed pixels; pixel noise from the doctor
  (u) and the median ``|vL - vR|`` (v); depth and range limits from the stereo depths
  ``fx b / d``; the repeated frames at the share the doctor finds (``repeated_frame_fraction``).
- ``[imu]``: white noise per axis from the doctor, or with the truth the residual of the file's
  twists against the truth's (robust sigma, median as a constant bias); velocity frame, scale and
  velocity timing (``velocity_direction_offset_s``) from the doctor.
- ``[landmarks]``: a corridor whose lateral and height bands come from the triangulated first
  observations of the tracks (in the IMU frame), its density fitted by simulation.
- ``[tracks]``: ``max_per_frame`` and ``max_length_frames`` from the file, drop-out probability and
  variation fitted by simulation (:func:`fit_counts`) so that obs/frame and the mean and median
  track length match ``visslam features``.
- ``[track_errors]``: the tracker-like track-error model (:mod:`simgen.track_errors`) fitted to the
  file's tracks against the truth poses, or without truth against the default SLAM filter's
  (:func:`track_errors_section`); it replaces the white ``[camera] noise_sigma_px``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from simgen.scenario import (CameraConfig, ImuConfig, LandmarksConfig, OutputConfig, Scenario, TrackErrorsConfig,
                             TracksConfig, TrajectoryConfig, parse_scenario)
from simgen.scenario_text import scenario_text
from simgen.twists import true_twists
from visslam.core import level, se3
from visslam.diagnostics.doctor import DoctorReport
from visslam.eval.external_truth import PoseTruth
from visslam.frontend.stats import FeatureStats, feature_stats
from visslam.io.dataset import Dataset

MAD_TO_SIGMA = 1.482602218505602
SMOOTH_SAMPLES = 3.0  # Gaussian std (samples) of the twist smoothing before dead reckoning
FIT_ITERATIONS = 6
CALIBRATION_ROUNDS = 3  # rounds of calibrate_track_errors
MIN_TRIANGULATION_DISPARITY_PX = 1.0  # below this a stereo depth says little
BAND_QUANTILES = (0.05, 0.95)  # of the landmarks' lateral offsets and heights
# the scalars the count fit matches (FeatureStats properties)
FIT_TARGETS = ("per_frame_mean", "length_mean", "length_median", "disparity_median_px", "far_fraction")
DAMPING = 0.8  # power of each ratio in the fit's updates (less overshoot)
TRACK_VARIATION = 0.6  # dropout_variation of the twin's tracks (0.3: the median track length 25 % long on 0027; 0.6 and 1.0: 17 %)
NEAR_QUANTILE = 0.8  # the near corridor holds this share of the observed ranges, the far band the rest
FAR_QUANTILE = 0.99  # the far band's visibility range


@dataclass(frozen=True)
class Twin:
    """A twin scenario and how it was measured.

    Attributes
    ----------
    text : the scenario TOML
    scenario : it, parsed
    poses_source : "truth", "truth + dead reckoning" or "dead reckoning"
    notes : what was measured, one line each (for the report)
    fit : per iteration of :func:`fit_counts`, the generated file's FIT_TARGETS
    """

    text: str
    scenario: Scenario
    poses_source: str
    notes: list[str] = field(default_factory=list)
    fit: list[dict[str, float]] = field(default_factory=list)


# ------------------------------------------------------------------ doctor's fixes


def fixed_dataset(dataset: Dataset, report: DoctorReport) -> Dataset:
    """The dataset with every fix the doctor found: mirrored rotation, inverted translation,
    velocity scale (``v / s``); the velocity frame is the report's and is handled by the caller."""
    from visslam.diagnostics.doctor import rotation_fixed
    from visslam.diagnostics.fixes import invert_translation

    out = rotation_fixed(dataset, report.rotation)
    if report.translation.verdict == "inverted":
        out = invert_translation(out)
    if report.scale.verdict == "scaled":
        from visslam.io.dataset import frozen_array

        out = replace(out, linear_velocity_imu=frozen_array(out.linear_velocity_imu / report.scale.scale))
    return out


def velocity_frame_of(report: DoctorReport) -> str:
    """``level`` when the doctor says so, else ``body`` (the course's convention)."""
    return "level" if report.velocity_frame.verdict == "level" else "body"


# ------------------------------------------------------------------ trajectory


def body_twists(dataset: Dataset, world_T_imu: NDArray, velocity_frame: str) -> NDArray[np.float64]:
    """(N, 6) the file's twists in the body frame (level velocities rotated by the poses' tilt)."""
    u = dataset.twists_imu.copy()
    if velocity_frame == "level":
        u[:, :3] = level.body_velocity(world_T_imu[:, :3, :3], u[:, :3])
    return u


def dead_reckoning(dataset: Dataset, velocity_frame: str = "body", start: NDArray | None = None,
                   smooth_samples: float = SMOOTH_SAMPLES) -> NDArray[np.float64]:
    """(N, 4, 4) poses from the twists, ``T[k+1] = T[k] exp(tau_k u_k^)`` (the seed motion model),
    the twists first smoothed by a Gaussian of ``smooth_samples`` samples (0 = none)."""
    u = dataset.twists_imu.copy()
    if smooth_samples > 0:
        u = gaussian_filter1d(u, smooth_samples, axis=0, mode="nearest")
    tau = dataset.tau_s
    T = np.empty((dataset.n_frames, 4, 4))
    T[0] = np.eye(4) if start is None else start
    for k in range(dataset.n_frames - 1):
        uk = u[k].copy()
        if velocity_frame == "level":
            uk[:3] = level.body_velocity(T[k, :3, :3], uk[:3])
        T[k + 1] = T[k] @ se3.exp(tau[k] * uk)
    return T


def truth_imu_poses(dataset: Dataset, truth: PoseTruth, velocity_frame: str = "body") -> NDArray[np.float64]:
    """(N, 4, 4) IMU poses: the truth's (camera poses through the dataset's extrinsic), frames
    without truth by dead reckoning from the nearest frame with truth (backwards before the first)."""
    N = dataset.n_frames
    T_body = np.asarray(truth.world_T_body, dtype=np.float64)
    if truth.body == "cam":
        T_body = T_body @ se3.inverse(dataset.camera.imu_T_cam)
    T = np.full((N, 4, 4), np.nan)
    T[truth.frames] = T_body
    have = np.zeros(N, bool)
    have[truth.frames] = True
    u = gaussian_filter1d(dataset.twists_imu, SMOOTH_SAMPLES, axis=0, mode="nearest")
    tau = dataset.tau_s

    def step(Tk: NDArray, k: int) -> NDArray:
        uk = u[k].copy()
        if velocity_frame == "level":
            uk[:3] = level.body_velocity(Tk[:3, :3], uk[:3])
        return se3.exp(tau[k] * uk)

    first = int(np.flatnonzero(have)[0])
    for k in range(first + 1, N):
        if not have[k]:
            T[k] = T[k - 1] @ step(T[k - 1], k - 1)
    for k in range(first - 1, -1, -1):
        T[k] = T[k + 1] @ se3.inverse(step(T[k + 1], k))
    return T


def pose_rows(t_s: NDArray, world_T_imu: NDArray) -> tuple[float, tuple[tuple[float, ...], ...]]:
    """The start time and the ``poses`` table rows ``[t_s, x, y, z, roll, pitch, yaw]`` (times from
    the first stamp, rounded to 1 ns; positions to 10 um, angles to 0.1 urad)."""
    ypr = Rotation.from_matrix(world_T_imu[:, :3, :3]).as_euler("ZYX")  # R = Rz(yaw) Ry(pitch) Rx(roll)
    ypr[:, 0] = np.unwrap(ypr[:, 0])
    start = max(float(t_s[0]), 0.0)  # start_time_s >= 0; a negative first stamp stays in the rows
    rel = np.round(t_s - start, 9)
    xyz = np.round(world_T_imu[:, :3, 3], 5)
    rpy = np.round(ypr[:, ::-1], 7)
    rows = tuple(tuple(float(x) for x in (rel[k], *xyz[k], *rpy[k])) for k in range(t_s.shape[0]))
    return start, rows


def trajectory_config(t_s: NDArray, world_T_imu: NDArray) -> TrajectoryConfig:
    """Kind ``poses``: one row per frame (N, 4, 4 poses at the stamps ``t_s``)."""
    start, rows = pose_rows(t_s, world_T_imu)
    dt = np.diff(t_s)
    step = np.linalg.norm(np.diff(world_T_imu[:, :3, 3], axis=0), axis=1)
    return TrajectoryConfig(kind="poses", n_frames=int(t_s.shape[0]), rate_hz=float(round(1.0 / np.median(dt), 6)),
                            start_time_s=start, speed_mps=float(round(min(step.sum() / dt.sum(), 100.0), 4)),
                            poses=rows)


# ------------------------------------------------------------------ camera and landmarks


def stereo_points_cam(dataset: Dataset, z_px: NDArray) -> tuple[NDArray, NDArray]:
    """Triangulated left-camera points (P, 3) of observations (P, 4) and the mask of those with
    disparity >= MIN_TRIANGULATION_DISPARITY_PX (the others are NaN)."""
    K, b = dataset.camera.K, float(dataset.camera.baseline_m)
    d = z_px[:, 0] - z_px[:, 2]
    ok = d >= MIN_TRIANGULATION_DISPARITY_PX
    depth = np.where(ok, K[0, 0] * b / np.where(ok, d, 1.0), np.nan)  # depth = fx b / d
    x = (z_px[:, 0] - K[0, 2]) / K[0, 0] * depth
    y = (z_px[:, 1] - K[1, 2]) / K[1, 1] * depth
    return np.stack([x, y, depth], axis=1), ok


def _fmt(v: list[float]) -> str:
    return "/".join(f"{x:.3g}" for x in v)


def _rounded(x: float, digits: int = 4) -> float:
    return float(round(float(x), digits))


def camera_config(dataset: Dataset, report: DoctorReport, stats: FeatureStats) -> CameraConfig:
    """K, baseline, true extrinsic and the stored-extrinsic quirks, image size, pixel noise, depth
    and range limits of ``dataset`` (the fixed one, :func:`fixed_dataset`)."""
    K = dataset.camera.K
    z = dataset.observations.z_px
    X = np.asarray(dataset.camera.imu_T_cam)
    R = X[:3, :3]
    U, _, Vt = np.linalg.svd(R)  # the nearest rotation: a stored matrix is orthonormal only to ~1e-7
    R = U @ Vt
    p_cam, ok = stereo_points_cam(dataset, z)
    depth = p_cam[ok, 2]
    rng_m = np.linalg.norm(p_cam[ok], axis=1)
    sigma_u = np.asarray(report.noise.sigma_px)[[0, 2]]
    if not np.all(np.isfinite(sigma_u)):
        sigma_u = np.array(CameraConfig().noise_sigma_px)[[0, 2]]
    # |vL - vR| of two independent N(0, s^2) rows: median 0.6745 sqrt(2) s
    sigma_v = float(np.median(np.abs(z[:, 1] - z[:, 3]))) / (0.6744897501960817 * np.sqrt(2.0)) if len(z) else 1.0
    d = z[:, 0] - z[:, 2]
    return CameraConfig(
        fx=_rounded(K[0, 0], 6), fy=_rounded(K[1, 1], 6), cx=_rounded(K[0, 2], 6), cy=_rounded(K[1, 2], 6),
        baseline_m=_rounded(dataset.camera.baseline_m, 6),
        width_px=int(np.ceil(max(z[:, 0].max(), z[:, 2].max(), 16))) + 1,
        height_px=int(np.ceil(max(z[:, 1].max(), z[:, 3].max(), 16))) + 1,
        imu_R_cam=tuple(tuple(float(round(v, 9)) for v in row) for row in R),
        imu_t_cam_m=tuple(_rounded(v, 6) for v in X[:3, 3]),
        mirror_stored_extrinsic=report.rotation.verdict == "mirrored",
        invert_stored_translation=report.translation.verdict == "inverted",
        min_depth_m=_rounded(max(np.quantile(depth, 0.002), 0.5), 3) if depth.size else 1.0,
        max_range_m=_rounded(np.quantile(rng_m, NEAR_QUANTILE), 2) if rng_m.size else 80.0,
        min_disparity_px=_rounded(max(np.quantile(d, 0.002), 0.0), 3) if d.size else 1.0,
        noise_sigma_px=tuple(_rounded(s, 4) for s in (sigma_u[0], sigma_v, sigma_u[1], sigma_v)),
        outlier_fraction=0.0,
    )


def landmarks_config(dataset: Dataset, stats: FeatureStats, near_range_m: float,
                     far_range_m: float) -> LandmarksConfig:
    """A near corridor and a far band whose lateral and height bands hold the central 90 % of the
    tracks' first triangulated points in the IMU frame (lateral |y|, height z) nearer and farther
    than ``near_range_m``; densities to be fitted (:func:`fit_counts`)."""
    seen = stats.first_frame >= 0
    p_cam, ok = stereo_points_cam(dataset, stats.first_z_px[seen])
    X = np.asarray(dataset.camera.imu_T_cam)
    p_imu = p_cam[ok] @ X[:3, :3].T + X[:3, 3]
    if p_imu.shape[0] < 20:
        return LandmarksConfig()
    far = np.linalg.norm(p_cam[ok], axis=1) > near_range_m

    def bands(p: NDArray, min_lateral: float) -> tuple[tuple[float, float], tuple[float, float]]:
        lat = np.quantile(np.abs(p[:, 1]), BAND_QUANTILES) if p.shape[0] >= 10 else np.array([min_lateral, 2 * min_lateral])
        hgt = np.quantile(p[:, 2], BAND_QUANTILES) if p.shape[0] >= 10 else np.array([0.0, 10.0])
        lo = max(float(lat[0]), min_lateral)
        return ((_rounded(lo, 2), _rounded(max(float(lat[1]), lo + 1.0), 2)),
                (_rounded(hgt[0], 2), _rounded(max(float(hgt[1]), float(hgt[0]) + 0.5), 2)))

    near_lat, near_h = bands(p_imu[~far], 0.5)
    far_lat, far_h = bands(p_imu[far], 1.0)
    return LandmarksConfig(corridor_density_per_m=1.0, lateral_m=near_lat, height_m=near_h,
                           far_density_per_m=0.05 if far.any() else 0.0, far_lateral_m=far_lat, far_height_m=far_h,
                           far_max_range_m=_rounded(far_range_m, 1), extend_m=_rounded(near_range_m, 1))


def far_fraction(dataset_or_obs: Dataset, near_range_m: float) -> float:
    """Share of the observations whose stereo range exceeds ``near_range_m`` (unreliable depths excluded)."""
    p, ok = stereo_points_cam(dataset_or_obs, dataset_or_obs.observations.z_px)
    r = np.linalg.norm(p[ok], axis=1)
    return float(np.mean(r > near_range_m)) if r.size else 0.0


# ------------------------------------------------------------------ IMU


def robust_sigma(x: NDArray) -> NDArray[np.float64]:
    """(..., 3) -> (3,) MAD-based std per axis around the median."""
    med = np.median(x, axis=0)
    return MAD_TO_SIGMA * np.median(np.abs(x - med), axis=0)


def imu_config(dataset: Dataset, report: DoctorReport, world_T_imu: NDArray | None) -> tuple[ImuConfig, str]:
    """White noise (the doctor's, or the residual against the truth's twists when ``world_T_imu``
    is the truth; its median then a constant bias), velocity frame and scale; and a note."""
    frame = velocity_frame_of(report)
    scale = float(report.scale.scale) if report.scale.verdict == "scaled" else 1.0
    # the velocity timing the doctor measures (0027: about -0.03 s), where it can be told
    delta = float(report.scale.delta_s)
    extra: dict[str, object] = {"velocity_direction_offset_s": _rounded(delta, 4)} if np.isfinite(delta) else {}
    if world_T_imu is not None:
        from simgen.generate import measured_frame

        u_true = measured_frame(true_twists(world_T_imu, dataset.timestamps_s), world_T_imu, frame)
        u_true[:, :3] *= scale
        r = (dataset.twists_imu - u_true)[:-1]  # the last column repeats the previous twist
        sv, sw = robust_sigma(r[:, :3]), robust_sigma(r[:, 3:])
        # the measured median is the bias, however small: a twin reproduces the file (0027: a gyro
        # bias of 2 standard errors drives half of dead reckoning's drift)
        bv, bw = np.median(r[:, :3], axis=0), np.median(r[:, 3:], axis=0)
        note = "IMU noise: the residual against the truth's twists (robust sigma; the median as a constant bias)"
    else:
        sv, sw = np.asarray(report.noise.sigma_v), np.asarray(report.noise.sigma_w)
        bv, bw = np.zeros(3), np.zeros(3)
        note = "IMU noise: the doctor's white-noise levels (no truth)"
    if not (np.all(np.isfinite(sv)) and np.all(np.isfinite(sw))):  # too few samples to measure
        sv = np.where(np.isfinite(sv), sv, ImuConfig().noise_sigma_v)
        sw = np.where(np.isfinite(sw), sw, ImuConfig().noise_sigma_w)
        note += "; not measurable on this file where the scenario default is written"
    cfg = ImuConfig(noise_sigma_v=tuple(_rounded(v, 4) for v in sv), noise_sigma_w=tuple(_rounded(v, 5) for v in sw),
                    bias_v=tuple(_rounded(v, 4) for v in bv), bias_w=tuple(_rounded(v, 5) for v in bw),
                    velocity_frame=frame, velocity_scale=_rounded(scale, 5), **extra)
    return cfg, note


# ------------------------------------------------------------------ tracks


def tracks_config(stats: FeatureStats) -> TracksConfig:
    """The file's per-frame maximum and longest track as caps; a first drop-out guess 1 / mean length,
    variation TRACK_VARIATION."""
    return TracksConfig(max_length_frames=int(stats.length_max), max_per_frame=int(stats.per_frame_max),
                        min_length_frames=int(max(stats.length_min, 1)),
                        dropout_probability=_rounded(min(1.0 / max(stats.length_mean, 1.0), 0.9), 5),
                        dropout_variation=TRACK_VARIATION)


def track_errors_section(dataset: Dataset, world_T_imu: NDArray,
                         repeated_pairs: NDArray | None = None) -> TrackErrorsConfig:
    """The fitted ``[track_errors]`` section (:func:`simgen.fit_tracks.fit_track_errors`).

    Parameters
    ----------
    dataset : the file (doctor's fixes applied)
    world_T_imu : (N, 4, 4) trusted poses: the truth, or without it the default SLAM filter's
        estimate (dead reckoning drifts metres over a track's life; the filter's estimate is
        locally accurate but was fitted to these tracks, so it hides part of their error)
    repeated_pairs : k of the doctor's repeated frame pairs (k, k+1): their steps are the
        ``repeated_frame_fraction`` quirk's, not jumps
    """
    from simgen.fit_tracks import fit_track_errors

    skip = None if repeated_pairs is None else np.concatenate([np.asarray(repeated_pairs) + 1,
                                                               np.asarray(repeated_pairs) + 2])
    return fit_track_errors(dataset, world_T_imu, skip_frames=skip)


def slam_poses(dataset: Dataset, velocity_frame: str) -> NDArray[np.float64]:
    """(N, 4, 4) the default SLAM filter's IMU poses of ``dataset`` (extrinsic already fixed)."""
    from visslam.filter.config import FilterConfig
    from visslam.filter.run import run_filter

    return np.asarray(run_filter(dataset, "slam", FilterConfig(fix_extrinsic="none", velocity_frame=velocity_frame)).world_T_imu)


def _stats_row(dataset: Dataset, near_range_m: float) -> dict[str, float]:
    stats = feature_stats(dataset.observations)
    out = {k: float(getattr(stats, k)) for k in FIT_TARGETS if k != "far_fraction"}
    out["far_fraction"] = far_fraction(dataset, near_range_m)
    return out


def fit_counts(sections: dict[str, object], target: Dataset, seed: int,
               iterations: int = FIT_ITERATIONS) -> tuple[dict[str, object], list[dict[str, float]]]:
    """Fit corridor density and range, far-band density, drop-out probability and variation by simulation.

    Each iteration generates the scenario (``seed``) and scales (by the ratios to the power
    DAMPING): the density by the ratio of obs/frame (real / twin), the drop-out probability by that
    of the geometric mean of the mean and median track length (twin / real), the near corridor's range ``camera.max_range_m`` by that of the median
    disparity (twin / real: nearer points, larger disparity), the far band's density by that of the share of observations beyond the
    near range (real / twin). Ratios are clipped to [1/3, 3]. The drop-out variation stays at
    TRACK_VARIATION: the median follows from the mean for near-geometric track lengths (it is
    checked, not fitted; a larger variation lengthens most tracks up to their visibility, so the
    median does not move monotonically with it).

    Returns
    -------
    the fitted sections, and the FIT_TARGETS of the file generated at each iteration (the last
    one is of the returned sections)
    """
    from simgen.generate import generate

    history: list[dict[str, float]] = []
    near_range = sections["camera"].max_range_m
    real = _stats_row(target, near_range)
    for it in range(iterations + 1):
        scenario = parse_scenario(scenario_text(sections, seed), "<twin>", for_file=False)
        sim = _stats_row(generate(scenario, seed), near_range)
        history.append(sim)
        if it == iterations:
            break
        lm, tr = sections["landmarks"], sections["tracks"]
        f = lambda a, b: float(np.clip(a / b, 1 / 3, 3.0)) ** DAMPING if b > 0 and np.isfinite(a / b) else 1.0  # noqa: E731
        density = lm.corridor_density_per_m * f(real["per_frame_mean"], sim["per_frame_mean"])
        lat = f(sim["disparity_median_px"], real["disparity_median_px"])
        # the geometric mean of the mean and median track length: the twin's lengths are less skewed
        # than a tracker's (0027: mean/median 1.6 against 1.2), so one p cannot match both; this
        # splits the miss between them (least squares of the two log ratios)
        p = tr.dropout_probability * f(np.sqrt(sim["length_mean"] * sim["length_median"]),
                                       np.sqrt(real["length_mean"] * real["length_median"]))
        far = lm.far_density_per_m * f(real["far_fraction"], sim["far_fraction"])
        cam = sections["camera"]
        near = float(np.clip(cam.max_range_m * lat, 2.0 * cam.min_depth_m, 0.99 * lm.far_max_range_m))
        sections["camera"] = replace(cam, max_range_m=_rounded(near, 2))
        sections["landmarks"] = replace(lm, corridor_density_per_m=_rounded(min(density, 300.0), 4),
                                        far_density_per_m=_rounded(min(far, 30.0), 5))
        sections["tracks"] = replace(tr, dropout_probability=_rounded(float(np.clip(p, 1e-4, 0.95)), 5))
    return sections, history


def calibrate_track_errors(sections: dict[str, object], target: Dataset, seed: int,
                           rounds: int = CALIBRATION_ROUNDS) -> tuple[dict[str, object], list[dict[str, list[float]]]]:
    """Scale the fitted drift steps and white part so that the doctor's pixel sigmas of the twin
    match the file's (indirect inference: one estimator, :func:`visslam.diagnostics.noise.diagnose`'s
    two-view fits of consecutive frames and of frames ``drift_gap`` apart, applied to both files).

    Why: the one-point-per-column fit reads everything that moves a track's residuals against the
    given poses as drift, the truth's and the calibration's small errors included; on 0027 the twin
    of the raw fit had doctor sigmas 3.7x (frame to frame) and 4-6x (10 frames) the file's. The
    jumps, which the fit finds robustly, are kept as fitted.

    Per channel, with ``s1, sg`` the sigmas at gap 1 and g: a random walk's steps add ``(g - 1) S``
    to ``sg^2 - s1^2``, so ``S <- S (file's excess / twin's excess)``; the white variance takes what
    is left of the frame-to-frame difference, ``W <- max(0, W + (file s1^2 - twin s1^2) - dS)``; the v
    rows' correlation follows the new white part each round (:func:`matched_row_correlation`).

    Returns
    -------
    the sections with the scaled ``[track_errors]``, and per round the twin's sigmas (``s1``, ``sg``)
    and the file's (``target``)
    """
    from simgen.generate import generate
    from visslam.diagnostics import noise

    real = noise.diagnose(target)
    R1, Rg = np.asarray(real.sigma_px, float), np.asarray(real.sigma_px_drift, float)
    history: list[dict[str, list[float]]] = []
    if not (np.all(np.isfinite(R1)) and np.all(np.isfinite(Rg))):
        return sections, history
    for it in range(rounds + 1):
        te = sections["track_errors"]
        scenario = parse_scenario(scenario_text(sections, seed), "<twin>", for_file=False)
        sim = noise.diagnose(generate(scenario, seed))
        T1, Tg = np.asarray(sim.sigma_px, float), np.asarray(sim.sigma_px_drift, float)
        history.append({"s1": T1.round(4).tolist(), "sg": Tg.round(4).tolist(), "target_s1": R1.round(4).tolist(),
                        "target_sg": Rg.round(4).tolist()})
        if it == rounds or not (np.all(np.isfinite(T1)) and np.all(np.isfinite(Tg))):
            break
        W, S = np.square(te.white_sigma_px), np.square(te.drift_step_px)
        excess_real, excess_twin = Rg**2 - R1**2, Tg**2 - T1**2
        ratio = np.where(excess_twin > 1e-9, np.clip(np.maximum(excess_real, 0.0) / np.maximum(excess_twin, 1e-9),
                                                     1e-2, 1e2), 1.0)
        S_new = S * ratio
        W_new = np.maximum(W + (R1**2 - T1**2) - (S_new - S), 0.0)
        sections["track_errors"] = matched_row_correlation(replace(
            te, white_sigma_px=tuple(_rounded(float(x), 5) for x in np.sqrt(W_new)),
            drift_step_px=tuple(_rounded(float(x), 5) for x in np.sqrt(S_new))), target)
    return sections, history


def matched_row_correlation(te: TrackErrorsConfig, dataset: Dataset) -> TrackErrorsConfig:
    """``[track_errors]`` with the v rows' left/right correlation set so that the white part gives the
    file's median ``|vL - vR|``: ``0.6745 s sqrt(2 (1 - rho))`` for two rows of sigma ``s``
    correlated ``rho`` (clipped to [0, 1]). The fit's correlation comes from the lag-1 steps, which
    after the calibration are mostly the drift's, not the white part that sets the row difference."""
    z = dataset.observations.z_px
    s_v = float(np.mean([te.white_sigma_px[1], te.white_sigma_px[3]]))
    if not len(z) or s_v <= 0:
        return te
    m = float(np.median(np.abs(z[:, 1] - z[:, 3])))
    rho = float(np.clip(1.0 - 0.5 * (m / (0.6744897501960817 * s_v)) ** 2, 0.0, 1.0))
    return replace(te, lr_correlation=(te.lr_correlation[0], _rounded(rho, 4)))


# ------------------------------------------------------------------ the twin


def build_twin(dataset: Dataset, truth: PoseTruth | None = None, *, seed: int = 0,
               iterations: int = FIT_ITERATIONS, report: DoctorReport | None = None,
               source: str = "the file") -> Twin:
    """The twin scenario of ``dataset`` (see the module docstring).

    Parameters
    ----------
    dataset : the file, as loaded
    truth : its truth poses paired with its frames (``visslam eval``'s pairing), or None
    seed : the twin's seed (the fit generates with it)
    iterations : rounds of :func:`fit_counts`
    report : the doctor's report of ``dataset`` (computed when None)
    source : how to name the file in the header
    """
    from visslam.diagnostics.doctor import examine

    report = examine(dataset) if report is None else report
    fixed = fixed_dataset(dataset, report)
    frame = velocity_frame_of(report)
    if truth is not None:
        world_T_imu = truth_imu_poses(fixed, truth, frame)
        n_truth = int(np.unique(truth.frames).size)
        poses_source = "truth" if n_truth == dataset.n_frames else "truth + dead reckoning"
    else:
        world_T_imu = dead_reckoning(fixed, frame)
        poses_source = "dead reckoning"
    world_T_imu = se3.inverse(world_T_imu[0]) @ world_T_imu  # world = the IMU at frame 0
    stats = feature_stats(dataset.observations)
    camera = camera_config(fixed, report, stats)
    p_cam, ok = stereo_points_cam(fixed, fixed.observations.z_px)
    far_range = float(np.quantile(np.linalg.norm(p_cam[ok], axis=1), FAR_QUANTILE)) if ok.any() else 500.0
    far_range = max(far_range, camera.max_range_m * 1.01)
    imu, imu_note = imu_config(fixed, report, world_T_imu if truth is not None else None)
    sections: dict[str, object] = {
        "trajectory": trajectory_config(dataset.timestamps_s, world_T_imu),
        "landmarks": landmarks_config(fixed, stats, camera.max_range_m, far_range),
        "camera": camera,
        "imu": imu,
        "tracks": tracks_config(stats),
        "output": OutputConfig(format=dataset.format, layout="sparse"),
    }
    fit_poses = world_T_imu if truth is not None else slam_poses(fixed, frame)
    track_errors = track_errors_section(fixed, fit_poses,
                                        report.repeats.frames if report.repeats.verdict == "found" else None)
    # the file's largest row difference as the tracker's row check (0027: 1 px, the course tracker's)
    sections["track_errors"] = replace(track_errors, max_row_diff_px=_rounded(max(stats.row_diff_max_px, 1e-3), 3))
    # the fitted white part stands for all the white pixel noise
    sections["camera"] = replace(sections["camera"], noise_sigma_px=(0.0, 0.0, 0.0, 0.0))
    if report.repeats.verdict == "found":  # the course files' repeated frames, at the measured share
        sections["camera"] = replace(sections["camera"], repeated_frame_fraction=_rounded(
            min(report.repeats.frames.size / max(report.repeats.n_pairs, 1), 0.45), 4))
    sections, history = fit_counts(sections, fixed, seed, iterations)
    sections, calibration = calibrate_track_errors(sections, fixed, seed, CALIBRATION_ROUNDS if iterations else 0)
    if calibration:  # the row check ends tracks by the errors' size: the counts again, with the new errors
        sections, history = fit_counts(sections, fixed, seed, iterations)
    notes = [f"trajectory: {poses_source}, {dataset.n_frames} frames with the file's time stamps",
             f"extrinsic: rotation {report.rotation.verdict}, translation {report.translation.verdict}; "
             f"velocity scale {report.scale.verdict}, velocity frame {report.velocity_frame.verdict} -> {imu.velocity_frame}",
             imu_note,
             f"repeated frames: {report.repeats.verdict}" + (
                 f" ({report.repeats.frames.size} of {report.repeats.n_pairs} pairs: repeated_frame_fraction)"
                 if report.repeats.verdict == "found" else ""),
             "track errors: [track_errors] fitted against the " + ("truth poses" if truth is not None
                                                                    else "default SLAM filter's poses (no truth)"),
             f"counts fitted in {iterations} rounds: obs/frame, track length mean and median, disparity median",
             *([f"track errors scaled in {len(calibration) - 1} rounds to the doctor's pixel sigmas: file "
                f"{_fmt(calibration[-1]['target_s1'])} px frame to frame, {_fmt(calibration[-1]['target_sg'])} px "
                f"over 10 frames; twin {_fmt(calibration[-1]['s1'])}, {_fmt(calibration[-1]['sg'])} px"]
               if calibration else [])]
    comments = [f"Twin of {source} written by simgen twin (poses from the {poses_source}).",
                *[n for n in notes], "Regenerate rather than edit: every number was measured on the file."]
    text = scenario_text(sections, seed, comments)
    return Twin(text=text, scenario=parse_scenario(text, "<twin>"), poses_source=poses_source, notes=notes,
                fit=history)
