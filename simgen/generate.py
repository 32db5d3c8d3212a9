"""Scenario + seed -> :class:`visslam.io.dataset.Dataset` with ground truth.

Randomness comes from ``np.random.SeedSequence(seed).spawn(len(STREAMS))``: one independent
Generator per concern (see :data:`STREAMS`; a new concern is appended at the end, so the
children of the older ones, and the files made without the new one, stay the same). With ``map_seed`` the map and trajectory
streams come from ``map_seed`` instead, so the world stays fixed while every noise and
track stream follows ``seed`` (Monte Carlo over noise only).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from simgen import calibration, limits, noise, repeats, trajectory
from simgen.scenario import CameraConfig, Scenario
from simgen.track_errors import equivalent_noise, row_check, track_errors
from simgen.tracks import TrackFormer, drop_short_tracks
from simgen.twists import offset_twists, poses_at, true_twists
from simgen.visibility import MAX_CANDIDATES_PER_BLOCK, visible_blocks
from simgen.world import World, build_world
from visslam.core import level, se3
from visslam.core.stereo import StereoCamera
from visslam.io.dataset import Dataset, GroundTruth, NoiseParams, Observations, frozen_array

# Order matters: it fixes which child of the SeedSequence feeds which concern. Children 7 and 8
# belong to ``simgen render`` (per-frame image noise ``spawn_key=(7, k)``, texture seed ``(8,)``;
# see simgen.render.sequence): generate draws nothing from them. New concerns go at the END:
# SeedSequence.spawn children keep their index, so older streams (and files) stay.
STREAMS = ("map", "trajectory", "motion", "pixel", "tracks", "outliers", "bias", "render_noise", "render_texture",
           "track_errors", "calibration", "repeats")
WORLD_STREAMS = ("map", "trajectory")


def streams(seed: int, map_seed: int | None = None) -> dict[str, np.random.Generator]:
    """Independent Generators per concern; world streams from ``map_seed`` when given."""
    own = dict(
        zip(STREAMS, (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(len(STREAMS))))
    )
    if map_seed is not None:
        world = dict(zip(STREAMS, np.random.SeedSequence(map_seed).spawn(len(STREAMS))))
        own.update({k: np.random.default_rng(world[k]) for k in WORLD_STREAMS})
    return own


def stereo_camera(cfg: CameraConfig) -> StereoCamera:
    """The rig of a scenario; the default rotation looks along IMU +x (KITTI-like)."""
    K = np.array([[cfg.fx, 0.0, cfg.cx], [0.0, cfg.fy, cfg.cy], [0.0, 0.0, 1.0]])
    R = (
        np.array(cfg.imu_R_cam)
        if cfg.imu_R_cam
        else np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    )
    imu_T_cam = np.eye(4)
    imu_T_cam[:3, :3] = R
    imu_T_cam[:3, 3] = cfg.imu_t_cam_m
    return StereoCamera(
        K=frozen_array(K), baseline_m=float(cfg.baseline_m), imu_T_cam=frozen_array(imu_T_cam)
    )


def stored_extrinsic(imu_T_cam: NDArray, camera_cfg, fmt: str) -> NDArray[np.float64]:
    """The extrinsic (4, 4) a file of format ``fmt`` stores, with the scenario's quirks: the mirrored
    rotation, the translation of the inverse transform (on the stored matrix: ``cam_T_imu`` in
    format A, ``imu_T_cam`` in B), an offset of the stored translation; returned as ``imu_T_cam``."""
    X = np.diag([1.0, -1.0, -1.0, 1.0]) @ imu_T_cam if camera_cfg.mirror_stored_extrinsic else np.array(imu_T_cam)
    if not (camera_cfg.invert_stored_translation or any(camera_cfg.stored_translation_offset_m)):
        return X
    S = se3.inverse(X) if fmt == "A" else X  # the matrix as the file stores it
    if camera_cfg.invert_stored_translation:
        S = S.copy()
        S[:3, 3] = -S[:3, :3].T @ S[:3, 3]  # [R, t] -> [R, -R' t], the inverse's translation
    S = S.copy()
    S[:3, 3] += np.asarray(camera_cfg.stored_translation_offset_m, float)
    return se3.inverse(S) if fmt == "A" else S


def stores_true_extrinsic(camera_cfg) -> bool:
    """Whether the file stores the true extrinsic (no quirk asked for)."""
    return not (camera_cfg.mirror_stored_extrinsic or camera_cfg.invert_stored_translation
                or any(camera_cfg.stored_translation_offset_m))


def stored_camera(camera: StereoCamera, camera_cfg: CameraConfig, fmt: str,
                  rng: np.random.Generator) -> StereoCamera:
    """The rig the file stores: ``camera`` (the true rig) itself when the scenario asks for no
    calibration error and no stored-extrinsic quirk; else the calibration errors
    (:mod:`simgen.calibration`, drawn from ``rng``) with the quirks (:func:`stored_extrinsic`)
    applied on the perturbed extrinsic. Unchanged parts are ``camera``'s own arrays."""
    if not calibration.perturbs(camera_cfg) and stores_true_extrinsic(camera_cfg):
        return camera
    rig = calibration.perturbed_camera(camera, camera_cfg, rng) if calibration.perturbs(camera_cfg) else camera
    X = rig.imu_T_cam if stores_true_extrinsic(camera_cfg) else stored_extrinsic(rig.imu_T_cam, camera_cfg, fmt)
    same = (camera_cfg.calibration_sigma_rotation_rad == 0 and camera_cfg.calibration_sigma_translation_m == 0
            and stores_true_extrinsic(camera_cfg))
    return StereoCamera(
        K=camera.K if np.array_equal(rig.K, camera.K) else rig.K,
        baseline_m=rig.baseline_m,
        imu_T_cam=camera.imu_T_cam if same else frozen_array(X),
    )


def measured_frame(u_body: NDArray, world_T_imu: NDArray, frame: str) -> NDArray[np.float64]:
    """True twists (N, 6) in the frame the file reports them in: the body twists, or with
    ``frame = "level"`` their linear parts in the level frame of the pose each step starts from,
    ``Rz(yaw)' R v_body`` (what ``visslam``'s level model inverts exactly)."""
    if frame == "body":
        return u_body
    out = u_body.copy()
    out[:, :3] = level.level_velocity(world_T_imu[:, :3, :3], u_body[:, :3])
    return out


def imu_twists(u_true: NDArray, world_T_imu: NDArray, t_s: NDArray, cfg) -> NDArray[np.float64]:
    """(N, 6) twists the IMU reports before bias and noise.

    The true ones ``u_true`` (N, 6) (in the file's velocity frame), or with ``[imu] time_offset_s``
    those of the shifted times (:func:`simgen.twists.offset_twists`); with
    ``velocity_direction_offset_s = d`` the body velocity of each column is then expressed in the
    body frame of ``d`` seconds later, ``R(t)' R(t + d)`` of the motion model
    (:func:`simgen.twists.poses_at`; ``exp(-d w^) v`` while the rate is constant), the error the
    doctor's velocity timing measures; last the velocity and gyro scales.
    """
    u = u_true
    offset, turn = float(cfg.time_offset_s), float(cfg.velocity_direction_offset_s)
    if offset != 0.0 or turn != 0.0:
        body, poses = offset_twists(world_T_imu, t_s, offset)
        if turn != 0.0:
            later = poses_at(world_T_imu, t_s, t_s + offset + turn)
            R = np.einsum("fji,fjk->fik", poses[:, :3, :3], later[:, :3, :3])  # R(t)' R(t + d)
            body = body.copy()
            body[:, :3] = np.einsum("fji,fj->fi", R, body[:, :3])  # v in the frame of t + d: R' v
        u = measured_frame(body, poses, cfg.velocity_frame)
    s_v, s_w = float(cfg.velocity_scale), float(cfg.angular_velocity_scale)
    if s_v == 1.0 and s_w == 1.0:
        return u
    return np.concatenate([s_v * u[:, :3], s_w * u[:, 3:]], axis=1)


def ground_truth_motion(scenario: Scenario, rng: np.random.Generator) -> tuple[NDArray, NDArray]:
    """Time stamps (N,) and poses (N, 4, 4) from the trajectory stream."""
    t_s = trajectory.timestamps(scenario.trajectory, rng)
    return t_s, trajectory.poses(scenario.trajectory, t_s, rng)


def observed_pairs(
    scenario: Scenario,
    camera: StereoCamera,
    world_T_imu: NDArray,
    world: World,
    rng: np.random.Generator,
    *,
    max_candidates: int = MAX_CANDIDATES_PER_BLOCK,
    progress: Callable[[float], None] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], NDArray[np.int64]]:
    """Visible pairs turned into tracks block of frames by block, so only the kept
    observations accumulate (never all visible pairs). Refuses (:class:`ScenarioError`)
    a world with too many candidate pairs before projecting any, and an output over the
    observation budget as soon as a block crosses it (see :mod:`simgen.limits`).

    Returns
    -------
    frame, landmark : (Q,) int64 kept observations, sorted by frame then landmark
    z_true : (Q, 4) their true pixels
    column : (Q,) int64 their columns
    """
    cam_cfg = scenario.camera
    former = TrackFormer(world.m_world.shape[0], scenario.tracks, rng)
    parts, n_kept = [], 0
    for k0, k1, f, j, z in visible_blocks(
        camera,
        world_T_imu,
        world.m_world,
        width=cam_cfg.width_px,
        height=cam_cfg.height_px,
        min_depth=cam_cfg.min_depth_m,
        max_range=world.range_m,
        min_disparity=cam_cfg.min_disparity_px,
        mesh=world.mesh if scenario.landmarks.occlusion else None,
        progress=progress,
        max_candidates=max_candidates,
        check_total=lambda n: limits.check_candidates(scenario, n),
    ):
        keep, col = former.feed(f, j, k0, k1)
        parts.append((f[keep], j[keep], z[keep], col))
        n_kept += keep.size
        limits.check_observations(scenario.source, n_kept, k1)
    return (
        np.concatenate([p[0] for p in parts]),
        np.concatenate([p[1] for p in parts]),
        np.concatenate([p[2] for p in parts]).reshape(-1, 4),
        np.concatenate([p[3] for p in parts]),
    )


def generate(
    scenario: Scenario,
    seed: int | None = None,
    *,
    map_seed: int | None = None,
    progress: Callable[[float], None] | None = None,
    world_out: list[World] | None = None,
    format: str | None = None,
) -> Dataset:
    """Generate the dataset of ``scenario``.

    Parameters
    ----------
    scenario : a validated scenario
    seed : seed of all streams; None = ``scenario.seed``
    map_seed : if given, map and trajectory streams come from it (the world stays fixed)
    progress : called with the fraction done in [0, 1]
    world_out : if given, the generated :class:`World` is appended (for previews)
    format : "A" or "B", the course format the file will be written in (default the scenario's
        ``[output] format``); the stored-extrinsic quirks act on the matrix that format stores

    Returns
    -------
    Dataset whose ground truth, noise parameters, scenario text and seed are filled in.
    """
    seed = scenario.seed if seed is None else int(seed)
    report = progress or (lambda f: None)
    rng = streams(seed, map_seed)
    cam_cfg = scenario.camera
    camera = stereo_camera(cam_cfg)

    t_s, world_T_imu = ground_truth_motion(scenario, rng["trajectory"])
    report(0.05)
    world = build_world(scenario, world_T_imu, rng["map"])
    if world_out is not None:
        world_out.append(world)
    report(0.15)
    N = t_s.shape[0]
    frame, landmark, z_true, column = observed_pairs(
        scenario, camera, world_T_imu, world, rng["tracks"], progress=lambda f: report(0.15 + 0.6 * f)
    )
    if scenario.tracks.min_length_frames > 1:
        keep, column = drop_short_tracks(column, scenario.tracks.min_length_frames)
        frame, landmark, z_true = frame[keep], landmark[keep], z_true[keep]
    report(0.75)
    n_cols = int(column.max()) + 1 if column.size else 0
    col_landmark = np.zeros(n_cols, dtype=np.int64)
    col_landmark[column] = landmark
    # the dataset's order: by frame, then column (the same order Observations uses)
    order = np.lexsort((column, frame))
    frame, column, z_true = frame[order], column[order], z_true[order]
    sigma_px = np.array(cam_cfg.noise_sigma_px)
    z = noise.pixel_noise(z_true, sigma_px, rng["pixel"])
    jumped = None
    if scenario.track_errors.active:  # off: nothing drawn, the file is what it was
        e_track, jumped = track_errors(scenario.track_errors, frame, column, rng["track_errors"])
        z = z + e_track
        if scenario.track_errors.max_row_diff_px > 0:  # the tracker's row check ends tracks
            keep = row_check(frame, column, z, scenario.track_errors.max_row_diff_px)
            if scenario.tracks.min_length_frames > 1:
                keep[keep] = drop_short_tracks(column[keep], scenario.tracks.min_length_frames)[0]
            frame, column, z, z_true, jumped = frame[keep], column[keep], z[keep], z_true[keep], jumped[keep]
            kept_cols = np.unique(column)  # still in order of their first frame: a track keeps its start
            column = np.searchsorted(kept_cols, column)
            col_landmark, n_cols = col_landmark[kept_cols], kept_cols.size
    z, is_outlier = noise.outliers(z, cam_cfg, rng["outliers"])
    repeated = None
    if cam_cfg.repeated_frame_fraction > 0:
        drawn = repeats.repeated_pairs(t_s.shape[0], float(cam_cfg.repeated_frame_fraction), rng["repeats"])
        z, is_outlier, repeated = repeats.repeat_frames(frame, column, z, is_outlier, drawn)
    report(0.85)

    imu_cfg = scenario.imu
    u_true = measured_frame(true_twists(world_T_imu, t_s), world_T_imu, imu_cfg.velocity_frame)
    tau = np.append(np.diff(t_s), 0.0)
    bias = noise.imu_bias(imu_cfg, tau, rng["bias"])
    u_written = imu_twists(u_true, world_T_imu, t_s, imu_cfg)
    u_meas = noise.imu_measurements(u_written, bias, imu_cfg, rng["motion"])
    fmt = (format or scenario.output.format).upper()
    stored = stored_camera(camera, cam_cfg, fmt, rng["calibration"])

    observations = Observations.from_arrays(frame, column, z, N, n_cols)
    gt = GroundTruth(
        world_T_imu=frozen_array(world_T_imu),
        m_world=frozen_array(world.m_world[col_landmark].reshape(n_cols, 3)),
        linear_velocity_imu=frozen_array(u_true[:, :3]),
        angular_velocity_imu=frozen_array(u_true[:, 3:]),
        outlier=frozen_array(is_outlier, np.bool_),
        bias_linear_velocity=None if bias is None else frozen_array(bias[:, :3]),
        bias_angular_velocity=None if bias is None else frozen_array(bias[:, 3:]),
        velocity_frame=scenario.imu.velocity_frame,
        imu_T_cam=None if stored.imu_T_cam is camera.imu_T_cam else frozen_array(camera.imu_T_cam),
        K=None if np.array_equal(stored.K, camera.K) else camera.K,
        baseline_m=None if stored.baseline_m == camera.baseline_m else float(camera.baseline_m),
        repeated_frames=None if repeated is None else frozen_array(repeated, np.int64),
        velocity_scale=float(imu_cfg.velocity_scale),
        angular_velocity_scale=float(imu_cfg.angular_velocity_scale),
        time_offset_s=float(imu_cfg.time_offset_s),
        velocity_direction_offset_s=float(imu_cfg.velocity_direction_offset_s),
        bias_correlation_time_s=float(imu_cfg.bias_correlation_time_s) if bias is not None else 0.0,
        z_px=None if jumped is None else frozen_array(z_true),
        jumped=None if jumped is None else frozen_array(jumped, np.bool_),
    )
    sigma_file, outlier_file = sigma_px, float(cam_cfg.outlier_fraction)
    if jumped is not None:  # no white sigma matches a drifting error: state what a front end would measure
        sigma_file, outlier_file = equivalent_noise(z, z_true, jumped | is_outlier)
    params = NoiseParams(
        sigma_linear_velocity=frozen_array(scenario.imu.noise_sigma_v),
        sigma_angular_velocity=frozen_array(scenario.imu.noise_sigma_w),
        sigma_pixel=frozen_array(sigma_file),
        outlier_fraction=outlier_file,
    )
    report(1.0)
    return Dataset(
        timestamps_s=frozen_array(t_s),
        linear_velocity_imu=frozen_array(u_meas[:, :3]),
        angular_velocity_imu=frozen_array(u_meas[:, 3:]),
        camera=stored,
        observations=observations,
        format=fmt,  # type: ignore[arg-type]
        ground_truth=gt,
        noise=params,
        scenario_toml=scenario.text,
        seed=seed,
    )
