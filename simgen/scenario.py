"""Scenario files: TOML -> frozen dataclasses, validated field by field.

Every field, its unit, default and allowed range is declared once here (see
:mod:`simgen.schema`); ``docs/scenarios.md`` is generated from these declarations by
``python -m simgen.scenario``.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import sys
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from simgen import limits
from simgen.errors import ScenarioError
from simgen.schema import convert, parse_section, section_markdown, spec

INF = math.inf


@dataclass(frozen=True)
class TrajectoryConfig:
    """Ground-truth motion at the camera rate."""

    kind: str = spec(
        "loop",
        "str",
        "motion: `drive` (car from a speed/yaw-rate profile), `waypoints` "
        "(smooth spline through points), `loop` (rounded city block), `figure8`, `helix` (3-D drone), "
        "`poses` (a table of poses with time stamps, e.g. a real drive's, as `simgen twin` writes)",
        choices=("drive", "waypoints", "loop", "figure8", "helix", "poses"),
    )
    n_frames: int = spec(
        400,
        "int",
        "number of frames N (at most 20000 with `[output] layout = \"dense\"`; see Limits)",
        lo=2,
        hi=300_000,
    )
    rate_hz: float = spec(10.0, "float", "camera rate", unit="Hz", lo=0.0, hi=1000.0, open_lo=True)
    start_time_s: float = spec(0.0, "float", "time stamp of frame 0", unit="s", lo=0.0, hi=1e10)
    timestamp_jitter_s: float = spec(
        0.0,
        "float",
        "std of Gaussian jitter of each time stamp (clipped to +-0.3/rate_hz so stamps stay increasing)",
        unit="s",
        lo=0.0,
        hi=1.0,
    )
    speed_mps: float = spec(
        10.0,
        "float",
        "cruise speed (drive, waypoints, loop, figure8: along the path; helix: horizontal)",
        unit="m/s",
        lo=0.0,
        hi=100.0,
    )
    profile: tuple = spec(
        (),
        "table",
        "drive: knots `[t_s, speed_mps, yaw_rate_rps]`, linearly "
        "interpolated; empty = a random profile of straights, turns and stops",
        unit="s, m/s, rad/s",
        n=3,
        lo=-1e9,
        hi=1e9,
        min_rows=1,
    )
    turn_rate_rps: float = spec(
        0.25, "float", "drive (random profile): peak yaw rate of a turn", unit="rad/s", lo=0.0, hi=3.0
    )
    turn_duration_s: float = spec(
        6.0, "float", "drive (random profile): duration of a turn", unit="s", lo=0.0, hi=1e4, open_lo=True
    )
    mean_straight_s: float = spec(
        15.0,
        "float",
        "drive (random profile): mean duration of a straight (exponentially distributed)",
        unit="s",
        lo=0.0,
        hi=1e5,
        open_lo=True,
    )
    stop_probability: float = spec(
        0.0,
        "float",
        "drive (random profile): probability that a straight ends in a full stop",
        lo=0.0,
        hi=1.0,
    )
    stop_duration_s: float = spec(
        5.0, "float", "drive (random profile): standstill time of a stop", unit="s", lo=0.0, hi=1e4
    )
    waypoints_m: tuple = spec(
        (),
        "table",
        "waypoints: `[x, y]` points in the world frame (at least 2)",
        unit="m",
        n=2,
        lo=-1e7,
        hi=1e7,
        min_rows=2,
    )
    closed: bool = spec(False, "bool", "waypoints: the spline closes back to the first point (periodic)")
    poses: tuple = spec(
        (),
        "table",
        "poses: rows `[t_s, x, y, z, roll, pitch, yaw]`, the IMU pose (`R = Rz(yaw) Ry(pitch) Rx(roll)`) at "
        "time `start_time_s + t_s` (t_s strictly increasing); with `n_frames` equal to the number of rows "
        "frame k is row k (its time stamp and pose exactly, no jitter), otherwise frames at `rate_hz` from "
        "the first row, poses between rows from a cubic spline of the position and the unwrapped angles",
        unit="s, m, rad",
        n=7,
        lo=-1e9,
        hi=1e9,
        min_rows=2,
    )
    block_length_m: float = spec(60.0, "float", "loop: block length along x", unit="m", lo=1.0, hi=1e5)
    block_width_m: float = spec(40.0, "float", "loop: block width along y", unit="m", lo=1.0, hi=1e5)
    corner_radius_m: float = spec(
        8.0,
        "float",
        "loop: radius of the rounded corners (at most half the smaller side)",
        unit="m",
        lo=0.5,
        hi=1e5,
    )
    lobe_radius_m: float = spec(
        30.0,
        "float",
        "figure8: lobe size R of the lemniscate of Gerono (the eight is 4R long, 2R wide)",
        unit="m",
        lo=1.0,
        hi=1e5,
    )
    helix_radius_m: float = spec(25.0, "float", "helix: horizontal radius", unit="m", lo=1.0, hi=1e5)
    climb_rate_mps: float = spec(0.5, "float", "helix: vertical speed", unit="m/s", lo=-50.0, hi=50.0)
    start_height_m: float = spec(10.0, "float", "helix: height of frame 0", unit="m", lo=-1e4, hi=1e4)
    roll_amplitude_rad: float = spec(
        0.15, "float", "helix: amplitude of the roll oscillation", unit="rad", lo=0.0, hi=1.2
    )
    pitch_amplitude_rad: float = spec(
        0.1, "float", "helix: amplitude of the pitch oscillation", unit="rad", lo=0.0, hi=1.2
    )
    attitude_period_s: float = spec(
        8.0, "float", "helix: period of the roll/pitch oscillations", unit="s", lo=0.0, hi=1e5, open_lo=True
    )
    hill_amplitude_m: float = spec(
        0.0,
        "float",
        "drive, waypoints, loop, figure8: rolling terrain, height `A sin(2 pi s / hill_wavelength_m)` "
        "at distance driven s; the vehicle pitches with the slope (0 = flat, the default)",
        unit="m",
        lo=0.0,
        hi=1e3,
    )
    hill_wavelength_m: float = spec(
        200.0,
        "float",
        "length of one hill and valley; on closed paths rounded so that a lap holds a whole number "
        "of them (the terrain repeats every lap)",
        unit="m",
        lo=1.0,
        hi=1e6,
    )


@dataclass(frozen=True)
class LandmarksConfig:
    """Where landmarks are and what can hide them."""

    corridor_density_per_m: float = spec(
        2.0,
        "float",
        "random points per metre of path in a corridor on both sides (0 = none)",
        unit="1/m",
        lo=0.0,
        hi=300.0,
    )
    density_variation: float = spec(
        0.0,
        "float",
        "corridor: coefficient of variation of the density "
        "between 20 m stretches of path (Gamma-distributed, mean 1; 0 = uniform)",
        lo=0.0,
        hi=5.0,
    )
    lateral_m: tuple = spec(
        (3.0, 30.0), "interval", "corridor: distance from the path, left or right", unit="m", lo=0.0, hi=1e4
    )
    height_m: tuple = spec(
        (-1.5, 10.0),
        "interval",
        "corridor: height band relative to the path (world z)",
        unit="m",
        lo=-1e4,
        hi=1e4,
    )
    extend_m: float = spec(
        80.0,
        "float",
        "the path is extended straight by this much before frame 0 and "
        "after frame N-1 when placing landmarks and buildings",
        unit="m",
        lo=0.0,
        hi=1e5,
    )
    world_laps: int = spec(
        4,
        "int",
        "closed paths (loop, figure8, closed waypoints) driven more often: landmarks and buildings "
        "are placed along the first this many laps only, later laps revisit them (so the world "
        "and the cost of a frame stop growing with n_frames; 1 = one world seen every lap)",
        lo=1,
        hi=20,
    )
    far_density_per_m: float = spec(
        0.0,
        "float",
        "far scenery (distant trees, hills): random points per metre of path in a second, "
        "wide band; they stay visible up to `far_max_range_m` (0 = none)",
        unit="1/m",
        lo=0.0,
        hi=30.0,
    )
    far_lateral_m: tuple = spec(
        (150.0, 400.0),
        "interval",
        "far scenery: distance from the path, left or right",
        unit="m",
        lo=0.0,
        hi=1e5,
    )
    far_height_m: tuple = spec(
        (0.0, 40.0),
        "interval",
        "far scenery: height band relative to the path (world z)",
        unit="m",
        lo=-1e5,
        hi=1e5,
    )
    far_max_range_m: float = spec(
        500.0,
        "float",
        "far scenery: visible within this distance from the left camera (instead of `camera.max_range_m`)",
        unit="m",
        lo=0.0,
        hi=1e6,
        open_lo=True,
    )
    urban_canyon: bool = spec(
        False,
        "bool",
        "build box buildings of random size along both sides of the "
        "path, plus a road-strip ground, as the scene mesh",
    )
    setback_m: float = spec(
        8.0, "float", "urban canyon: distance from the path to the facades", unit="m", lo=0.5, hi=1e4
    )
    building_length_m: tuple = spec(
        (10.0, 40.0), "interval", "urban canyon: facade length along the path", unit="m", lo=1.0, hi=1e4
    )
    building_depth_m: tuple = spec(
        (8.0, 20.0), "interval", "urban canyon: building depth away from the road", unit="m", lo=1.0, hi=1e4
    )
    building_height_m: tuple = spec(
        (6.0, 30.0), "interval", "urban canyon: building height above ground", unit="m", lo=1.0, hi=1e4
    )
    building_gap_m: tuple = spec(
        (2.0, 12.0), "interval", "urban canyon: gap between neighbouring buildings", unit="m", lo=0.0, hi=1e4
    )
    ground_z_m: float = spec(
        -1.7, "float", "urban canyon: height of the road-strip ground", unit="m", lo=-1e4, hi=1e4
    )
    mesh_file: str = spec(
        "",
        "str",
        "a mesh file (obj, ply, stl, glb) added to the scene mesh; relative "
        "paths are relative to the scenario file",
    )
    mesh_scale: float = spec(
        1.0, "float", "scale applied to `mesh_file` vertices", lo=0.0, hi=1e6, open_lo=True
    )
    mesh_translation_m: tuple = spec(
        (0.0, 0.0, 0.0),
        "vec",
        "translation applied to `mesh_file` after scaling",
        unit="m",
        n=3,
        lo=-1e7,
        hi=1e7,
    )
    surface_density_per_m2: float = spec(
        0.05,
        "float",
        "points sampled per square metre of scene-mesh surface (downward-facing faces excluded)",
        unit="1/m^2",
        lo=0.0,
        hi=1.0,
    )
    occlusion: bool = spec(True, "bool", "the scene mesh hides landmarks behind it (ray casting)")
    points_m: tuple = spec(
        (), "table", "extra landmarks at fixed world positions `[x, y, z]`", unit="m", n=3, lo=-1e7, hi=1e7
    )


@dataclass(frozen=True)
class CameraConfig:
    """Rectified stereo rig, visibility limits and pixel noise."""

    fx: float = spec(552.554261, "float", "focal length, u", unit="px", lo=0.0, hi=1e6, open_lo=True)
    fy: float = spec(552.554261, "float", "focal length, v", unit="px", lo=0.0, hi=1e6, open_lo=True)
    cx: float = spec(682.049453, "float", "principal point, u", unit="px", lo=-1e6, hi=1e6)
    cy: float = spec(238.769549, "float", "principal point, v", unit="px", lo=-1e6, hi=1e6)
    baseline_m: float = spec(0.6, "float", "stereo baseline", unit="m", lo=0.0, hi=1e3, open_lo=True)
    width_px: int = spec(
        1408, "int", "image width; a pixel is inside when 0 <= u < width", unit="px", lo=16, hi=100_000
    )
    height_px: int = spec(
        377, "int", "image height; inside when 0 <= v < height", unit="px", lo=16, hi=100_000
    )
    imu_R_cam: tuple = spec(
        (),
        "table",
        "rotation of the left optical frame in the IMU frame (3 rows of 3); "
        "empty = KITTI-like: optical z along IMU +x, x along -y, y along -z",
        n=3,
        lo=-1.0,
        hi=1.0,
        min_rows=3,
    )
    imu_t_cam_m: tuple = spec(
        (0.0, 0.0, 0.0), "vec", "position of the left camera in the IMU frame", unit="m", n=3, lo=-1e3, hi=1e3
    )
    mirror_stored_extrinsic: bool = spec(
        False,
        "bool",
        "store `diag(1, -1, -1, 1) @ imu_T_cam` in the file "
        "instead of the true extrinsic, reproducing the mirrored extrinsic of the "
        "real 03.npz (observations still come from the true rig)",
    )
    invert_stored_translation: bool = spec(
        False,
        "bool",
        "store the extrinsic with the translation of its inverse transform (the stored matrix "
        "`[R, t]` becomes `[R, -R' t]`: `cam_T_imu` in format A, `imu_T_cam` in B), the quirk of the "
        "course's format A files (0027.npz); applied after `mirror_stored_extrinsic`, the true "
        "extrinsic in `gt_imu_T_cam`",
    )
    stored_translation_offset_m: tuple = spec(
        (0.0, 0.0, 0.0),
        "vec",
        "added to the translation of the stored extrinsic matrix (after the other quirks): a "
        "miscalibrated lever arm; the true extrinsic in `gt_imu_T_cam`",
        unit="m",
        n=3,
        lo=-1e3,
        hi=1e3,
    )
    calibration_sigma_focal_px: float = spec(
        0.0,
        "float",
        "calibration error: the stored `fx` and `fy` each get an independent N(0, sigma^2) error (at "
        "most 5 % of the smaller focal length); the observations come from the true camera, whose K "
        "is in `gt_K` (the errors are drawn from their own stream, see docs/scenarios.md)",
        unit="px",
        lo=0.0,
        hi=1e4,
    )
    calibration_sigma_principal_px: float = spec(
        0.0,
        "float",
        "calibration error: the stored `cx` and `cy` each get an independent N(0, sigma^2) error; the true "
        "K in `gt_K`",
        unit="px",
        lo=0.0,
        hi=1e4,
    )
    calibration_sigma_baseline_m: float = spec(
        0.0,
        "float",
        "calibration error: the stored baseline gets an N(0, sigma^2) error (at most 5 % of `baseline_m`); "
        "the true one in `gt_baseline_m`",
        unit="m",
        lo=0.0,
        hi=1e3,
    )
    calibration_sigma_rotation_rad: float = spec(
        0.0,
        "float",
        "calibration error: the stored extrinsic rotation is `exp(xi^) R` with `xi ~ N(0, sigma^2 I)` "
        "(a small random rotation in the IMU frame); the stored-extrinsic quirks act on the perturbed "
        "extrinsic, the true one in `gt_imu_T_cam`",
        unit="rad",
        lo=0.0,
        hi=0.5,
    )
    calibration_sigma_translation_m: float = spec(
        0.0,
        "float",
        "calibration error: the stored camera position in the IMU frame gets an N(0, sigma^2 I) error "
        "(before the stored-extrinsic quirks); the true extrinsic in `gt_imu_T_cam`",
        unit="m",
        lo=0.0,
        hi=1e3,
    )
    min_depth_m: float = spec(
        1.0,
        "float",
        "a landmark is visible only beyond this depth (optical z)",
        unit="m",
        lo=0.0,
        hi=1e5,
        open_lo=True,
    )
    max_range_m: float = spec(
        80.0,
        "float",
        "... and within this distance from the left camera",
        unit="m",
        lo=0.0,
        hi=1e6,
        open_lo=True,
    )
    min_disparity_px: float = spec(
        1.0, "float", "... and with true disparity uL - uR at least this", unit="px", lo=0.0, hi=1e5
    )
    noise_sigma_px: tuple = spec(
        (1.0, 1.0, 1.0, 1.0),
        "vec",
        "std of independent Gaussian noise on uL, vL, uR, vR (vR's true value equals vL's)",
        unit="px",
        n=4,
        lo=0.0,
        hi=1e3,
    )
    outlier_fraction: float = spec(
        0.0,
        "float",
        "fraction of observations replaced by a wrong pixel "
        "tuple (still inside both images, disparity >= minimum)",
        lo=0.0,
        hi=0.9,
    )
    repeated_frame_fraction: float = spec(
        0.0,
        "float",
        "share of frame pairs (k, k+1) in which every column seen in both frames gets at k+1 exactly its "
        "pixels of frame k (new columns at k+1 are normal), the course files' repeated frames (8 % of "
        "0027.npz's pairs, 15 % of 03.npz's, measured by `visslam doctor`); as there, repeated pairs are "
        "isolated (never two in a row) and irregularly spaced (a chain: after a repeat none, else one with "
        "probability f / (1 - f); see simgen/repeats.py). The frames k+1 in `gt_repeated_frames`",
        lo=0.0,
        hi=0.45,
    )


@dataclass(frozen=True)
class ImuConfig:
    """Twist measurement noise: measured = true + bias + N(0, sigma^2) per sample and axis."""

    noise_sigma_v: tuple = spec(
        (0.05, 0.05, 0.05),
        "vec",
        "white noise std of linear velocity, per sample and axis",
        unit="m/s",
        n=3,
        lo=0.0,
        hi=100.0,
    )
    noise_sigma_w: tuple = spec(
        (0.005, 0.005, 0.005),
        "vec",
        "white noise std of angular velocity, per sample and axis",
        unit="rad/s",
        n=3,
        lo=0.0,
        hi=10.0,
    )
    bias_v: tuple = spec(
        (0.0, 0.0, 0.0),
        "vec",
        "constant bias of linear velocity (initial value of the walk)",
        unit="m/s",
        n=3,
        lo=-100.0,
        hi=100.0,
    )
    bias_w: tuple = spec(
        (0.0, 0.0, 0.0), "vec", "constant bias of angular velocity", unit="rad/s", n=3, lo=-10.0, hi=10.0
    )
    bias_walk_v: tuple = spec(
        (0.0, 0.0, 0.0),
        "vec",
        "random-walk intensity of the linear velocity bias: b[k+1] = b[k] + sqrt(tau_k) N(0, q^2)",
        unit="m/s/sqrt(s)",
        n=3,
        lo=0.0,
        hi=100.0,
    )
    bias_walk_w: tuple = spec(
        (0.0, 0.0, 0.0),
        "vec",
        "random-walk intensity of the angular velocity bias",
        unit="rad/s/sqrt(s)",
        n=3,
        lo=0.0,
        hi=10.0,
    )
    bias_correlation_time_s: float = spec(
        0.0,
        "float",
        "correlation time T of the bias walks (both `bias_walk_v` and `bias_walk_w`): 0 = the pure "
        "random walk above; T > 0 makes each axis a first-order Gauss-Markov process around the "
        "constant bias, `db = -(b - b0)/T dt + q dW`, discretised exactly: `b[k+1] - b0 = phi (b[k] - b0) "
        "+ q sqrt(T/2 (1 - phi^2)) N(0, 1)`, `phi = exp(-tau_k/T)`. `q` keeps its meaning and unit "
        "(the walk's intensity: for times much shorter than T the bias wanders as the random walk "
        "does); the stationary std is `q sqrt(T/2)` and the process starts stationary (`b[0] - b0 ~ "
        "N(0, q^2 T/2)`); T in `gt_bias_correlation_time_s`",
        unit="s",
        lo=0.0,
        hi=1e6,
    )
    velocity_frame: str = spec(
        "body",
        "str",
        "frame of the written `linear_velocity` (and `gt_linear_velocity`): `body` (the course's "
        "convention) or `level`, heading-only as KITTI's OXTS `vf, vl, vu` (the body velocity with "
        "roll and pitch removed, `R_tilt v_body` at the pose where the step starts); noise and bias "
        "are added in that frame",
        choices=("body", "level"),
    )
    velocity_scale: float = spec(
        1.0,
        "float",
        "scale factor of the written linear velocity: `linear_velocity = s v + bias + noise` with "
        "`v` the true velocity (`gt_linear_velocity`) and `s` in `gt_velocity_scale`",
        lo=0.5,
        hi=2.0,
    )
    angular_velocity_scale: float = spec(
        1.0,
        "float",
        "scale factor of the written angular velocity (a gyro scale error): `angular_velocity = s w + "
        "bias + noise` with `w` the true rate (`gt_angular_velocity`) and `s` in "
        "`gt_angular_velocity_scale`",
        lo=0.5,
        hi=2.0,
    )
    time_offset_s: float = spec(
        0.0,
        "float",
        "clock offset of the IMU against the images: twist column k holds the true twist at time "
        "`t_k + offset` (both velocities; bias, scales and noise added after). Exact for the course's "
        "motion model: the true pose between frames is `T_j exp((t - t_j) u_j^)` (extrapolated with "
        "the first/last twist beyond the ends) and column k is the twist that carries the pose at "
        "`t_k + offset` to the pose at `t_(k+1) + offset` in `tau_k`; `gt_linear_velocity` and "
        "`gt_angular_velocity` stay the twists at `t_k`, the offset is in `gt_time_offset_s`",
        unit="s",
        lo=-10.0,
        hi=10.0,
    )
    velocity_direction_offset_s: float = spec(
        0.0,
        "float",
        "the written linear velocity is expressed in the body frame of `d` seconds later: `R(t)' R(t + d) "
        "v` in the course's motion model (`exp(-d w^) v` at a constant rate), the velocity timing the "
        "doctor measures (`visslam doctor`, velocity scale line: delta about -0.03 s on 0027.npz); "
        "unlike `time_offset_s`, whose shift a car's forward velocity hides, it turns the velocity "
        "sideways in turns; `d` in `gt_velocity_direction_offset_s`",
        unit="s",
        lo=-10.0,
        hi=10.0,
    )


@dataclass(frozen=True)
class TracksConfig:
    """Front-end behaviour: how visible landmarks become feature tracks (columns)."""

    max_length_frames: int = spec(
        0,
        "int",
        "a track ends after this many frames (0 = unlimited); a re-detection starts a new column",
        unit="frames",
        lo=0,
        hi=10_000_000,
    )
    dropout_probability: float = spec(
        0.0, "float", "per-frame probability that a running track is lost", lo=0.0, hi=1.0, open_hi=True
    )
    dropout_variation: float = spec(
        0.0,
        "float",
        "coefficient of variation of the drop-out probability between tracks: each new track "
        "draws its own from a Gamma with mean `dropout_probability` (clipped below 1), so some "
        "features track much longer than others, as in real data (0 = the same for all)",
        lo=0.0,
        hi=10.0,
    )
    max_per_frame: int = spec(
        0,
        "int",
        "cap of features per frame (0 = none); running tracks are kept "
        "first, new detections fill the rest at random",
        lo=0,
        hi=100_000,
    )
    min_length_frames: int = spec(
        1,
        "int",
        "tracks shorter than this are left out of the file after they are formed (the course files "
        "have none shorter than 3 frames, as `visslam track --min-track-length 3`); the per-frame "
        "cap counted them; columns are renumbered in order of their first frame (1 = keep all)",
        unit="frames",
        lo=1,
        hi=10_000_000,
    )


@dataclass(frozen=True)
class TrackErrorsConfig:
    """Tracker-like errors along each track (column), on top of ``[camera] noise_sigma_px``
    (see :mod:`simgen.track_errors`). All off by default; on when any of ``white_sigma_px``,
    ``drift_step_px`` or ``jump_rate_per_frame`` is non-zero. Age ``a`` = frames since the
    track's first observation (0 at it). Error of channel c at age a: ``white + drift + jumps``."""

    white_sigma_px: tuple = spec(
        (0.0, 0.0, 0.0, 0.0),
        "vec",
        "scale of the white part on uL, vL, uR, vR, drawn per observation (Gaussian sigma, or the "
        "Student-t scale when `white_dof` > 0); a fitted set replaces `[camera] noise_sigma_px` (set that to 0)",
        unit="px",
        n=4,
        lo=0.0,
        hi=1e3,
    )
    white_dof: float = spec(
        0.0,
        "float",
        "degrees of freedom of the white part's Student-t (heavy tails; one chi-square draw per "
        "observation shared by its four channels); 0 = Gaussian, else at least 1",
        lo=0.0,
        hi=1e4,
    )
    drift_step_px: tuple = spec(
        (0.0, 0.0, 0.0, 0.0),
        "vec",
        "std of the drift's Gaussian step per frame on uL, vL, uR, vR: `d(0) = 0`, "
        "`d(a) = drift_ar d(a-1) + step`, so the error grows with the age of the track as LK drift does",
        unit="px/frame",
        n=4,
        lo=0.0,
        hi=1e2,
    )
    drift_dof: float = spec(
        0.0,
        "float",
        "degrees of freedom of the drift steps' Student-t (a tracker that now and then slips by more "
        "than its usual step; one chi-square draw per observation shared by its four channels); "
        "0 = Gaussian, else at least 1",
        lo=0.0,
        hi=1e4,
    )
    drift_ar: float = spec(
        1.0,
        "float",
        "AR(1) coefficient of the drift (1 = random walk; below 1 it levels off at "
        "`drift_step_px / sqrt(1 - drift_ar^2)`)",
        lo=0.0,
        hi=1.0,
    )
    lr_correlation: tuple = spec(
        (0.0, 0.0),
        "vec",
        "correlation of the right image's error with the left's, `[u, v]`, for the white part and the "
        "drift steps (`uR`'s draw = rho_u `uL`'s + sqrt(1 - rho_u^2) own); 1 = vR a copy of vL",
        n=2,
        lo=0.0,
        hi=1.0,
    )
    jump_rate_per_frame: float = spec(
        0.0,
        "float",
        "hazard of a jump at age 1: the probability that the feature slides onto another point between "
        "two frames; a jump is a step offset kept for the rest of the track",
        unit="1/frame",
        lo=0.0,
        hi=1.0,
    )
    jump_rate_growth: float = spec(
        0.0,
        "float",
        "growth of the jump hazard with age: `h(a) = jump_rate_per_frame * a^jump_rate_growth` "
        "(capped at 1; 0 = the same at every age)",
        lo=0.0,
        hi=4.0,
    )
    jump_min_px: float = spec(
        3.0, "float", "smallest jump in the left image (length of the `uL, vL` step)", unit="px", lo=0.0, hi=1e4
    )
    jump_scale_px: float = spec(
        5.0,
        "float",
        "mean of the jump length beyond `jump_min_px` (exponential); the direction is uniform",
        unit="px",
        lo=0.0,
        hi=1e4,
    )
    jump_disparity_sigma_px: float = spec(
        0.0,
        "float",
        "std of the disparity change at a jump (the other point's depth differs): uR steps by "
        "uL's step minus it, vR by vL's",
        unit="px",
        lo=0.0,
        hi=1e3,
    )
    max_row_diff_px: float = spec(
        0.0,
        "float",
        "the course tracker's stereo check: a track ends at its first observation whose `|vL - vR|` "
        "exceeds this (the course files have none above 1 px), before outliers and repeated frames "
        "are applied; tracks left shorter than `[tracks] min_length_frames` go too (0 = off)",
        unit="px",
        lo=0.0,
        hi=1e4,
    )

    @property
    def active(self) -> bool:
        """Whether the model adds anything (off: no stream drawn, no truth key written)."""
        return bool(any(self.white_sigma_px) or any(self.drift_step_px) or self.jump_rate_per_frame > 0)


@dataclass(frozen=True)
class OutputConfig:
    """File layout of ``simgen generate`` (overridden by ``--format``)."""

    format: str = spec(
        "B",
        "str",
        "course format B (`imu_T_cam`, `angular_velocity`) or A (`cam_T_imu`, `rotational_velocity`)",
        choices=("A", "B"),
    )
    layout: str = spec(
        "dense",
        "str",
        "observations as the course's dense `features` (4, M, N) (at most 20000 frames: its size "
        "grows as N^2), or `sparse`: only the observations (`obs_frame`, `obs_column`, `obs_z`, "
        "`n_columns`, `gt_obs_outlier`), which `visslam` reads too (any length)",
        choices=("dense", "sparse"),
    )


@dataclass(frozen=True)
class TopLevel:
    seed: int = spec(0, "int", "default seed of all random streams", lo=0, hi=2**63 - 1)


SECTIONS: dict[str, type] = {
    "trajectory": TrajectoryConfig,
    "landmarks": LandmarksConfig,
    "camera": CameraConfig,
    "imu": ImuConfig,
    "tracks": TracksConfig,
    "track_errors": TrackErrorsConfig,
    "output": OutputConfig,
}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario.

    Attributes
    ----------
    seed : default seed (``generate(seed=None)`` uses it)
    trajectory, landmarks, camera, imu, tracks, track_errors, output : the sections
    source : file name (or label) it came from, used in error messages
    text : the TOML text, stored in generated files
    base_dir : folder that relative ``mesh_file`` paths are resolved against
    """

    seed: int = 0
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    landmarks: LandmarksConfig = field(default_factory=LandmarksConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    tracks: TracksConfig = field(default_factory=TracksConfig)
    track_errors: TrackErrorsConfig = field(default_factory=TrackErrorsConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    source: str = "<scenario>"
    text: str = ""
    base_dir: str = "."

    def mesh_path(self) -> Path | None:
        """The resolved ``landmarks.mesh_file`` or None."""
        if not self.landmarks.mesh_file:
            return None
        p = Path(self.landmarks.mesh_file)
        return p if p.is_absolute() else Path(self.base_dir) / p


def load_scenario(path: str | Path, *, for_file: bool = True) -> Scenario:
    """Read and validate a scenario TOML file (raises :class:`ScenarioError`).

    ``for_file=False`` when the dataset stays in memory (the generator plugin of ``visslam
    montecarlo``): the output layout's own limit is not checked then."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(p, None, "no such file") from None
    except OSError as exc:
        raise ScenarioError(p, None, f"cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(p, None, f"cannot be read ({exc})") from None
    return parse_scenario(text, str(p), base_dir=str(p.resolve().parent), for_file=for_file)


def parse_scenario(text: str, source: str, base_dir: str = ".", *, for_file: bool = True) -> Scenario:
    """Validate scenario TOML ``text``; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, None, f"not valid TOML ({exc})") from None
    allowed = ["seed", *SECTIONS]
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        from simgen.schema import did_you_mean

        raise ScenarioError(source, unknown[0], f"unknown field or section{did_you_mean(unknown[0], allowed)} "
                                                f"(allowed: {', '.join(allowed)})")
    seed_spec = fields(TopLevel)[0].metadata["spec"]
    seed = convert(source, "seed", seed_spec, data["seed"]) if "seed" in data else 0
    sections = {name: parse_section(cls, data.get(name, {}), source, name) for name, cls in SECTIONS.items()}
    scenario = Scenario(seed=seed, source=source, text=text, base_dir=base_dir, **sections)
    _check_cross_fields(scenario, for_file=for_file)
    return scenario


def _check_cross_fields(s: Scenario, for_file: bool = True) -> None:
    """Constraints that involve more than one field."""
    t, c, lm = s.trajectory, s.camera, s.landmarks
    src = s.source
    if t.timestamp_jitter_s > 0.3 / t.rate_hz:
        raise ScenarioError(
            src,
            "trajectory.timestamp_jitter_s",
            f"must be in [0, 0.3 / rate_hz] = [0, {0.3 / t.rate_hz:g}] s, got {t.timestamp_jitter_s}",
        )
    if t.kind == "waypoints" and len(t.waypoints_m) < (3 if t.closed else 2):
        raise ScenarioError(
            src,
            "trajectory.waypoints_m",
            f"kind 'waypoints' needs at least "
            f"{3 if t.closed else 2} points{' when closed' if t.closed else ''}, "
            f"got {len(t.waypoints_m)}",
        )
    if t.kind == "waypoints" and any(a == b for a, b in itertools.pairwise(t.waypoints_m)):
        raise ScenarioError(src, "trajectory.waypoints_m", "consecutive points must differ")
    if t.kind == "poses":
        _check_pose_table(t, src)
    if t.kind == "drive" and t.profile:
        times = [row[0] for row in t.profile]
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise ScenarioError(src, "trajectory.profile", "knot times t_s must be strictly increasing")
        if any(row[1] < 0 or row[1] > 100 for row in t.profile):
            raise ScenarioError(src, "trajectory.profile", "speed_mps of each knot must be in [0, 100]")
    if t.kind == "loop" and t.corner_radius_m > 0.5 * min(t.block_length_m, t.block_width_m):
        raise ScenarioError(
            src,
            "trajectory.corner_radius_m",
            "must be in [0.5, min(block_length_m, "
            f"block_width_m) / 2] = [0.5, {0.5 * min(t.block_length_m, t.block_width_m):g}] m, "
            f"got {t.corner_radius_m}",
        )
    if t.kind in ("loop", "figure8", "waypoints", "helix") and t.speed_mps <= 0:
        raise ScenarioError(
            src, "trajectory.speed_mps", f"kind '{t.kind}' needs a speed in (0, 100] m/s, got 0"
        )
    if t.hill_amplitude_m > 0 and t.kind == "poses":
        raise ScenarioError(src, "trajectory.hill_amplitude_m", "kind 'poses' carries its own heights; set it to 0")
    if t.hill_amplitude_m > 0 and t.kind == "helix":
        raise ScenarioError(src, "trajectory.hill_amplitude_m", "applies to ground vehicles (drive, waypoints, "
                            "loop, figure8), not to kind 'helix'; set it to 0")
    if t.hill_amplitude_m > 0 and lm.urban_canyon:
        raise ScenarioError(src, "trajectory.hill_amplitude_m", "the urban canyon's buildings and ground are "
                            "flat; set hill_amplitude_m to 0 or landmarks.urban_canyon to false")
    if c.imu_R_cam:
        R = np.array(c.imu_R_cam)
        if not (np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0):
            raise ScenarioError(src, "camera.imu_R_cam", "must be a rotation matrix (orthonormal, det +1)")
    T_gm = s.imu.bias_correlation_time_s
    for name, limit, unit in (("bias_walk_v", 100.0, "m/s"), ("bias_walk_w", 10.0, "rad/s")):
        stationary = max(getattr(s.imu, name)) * math.sqrt(T_gm / 2)
        if stationary > limit:  # the range of the constant bias: a file beyond it is refused when read
            raise ScenarioError(src, "imu.bias_correlation_time_s", f"gives the {name} Gauss-Markov bias a stationary "
                                f"std q sqrt(T/2) = {stationary:.3g} {unit}, above {limit:g} {unit}; shorten T or q")
    if c.calibration_sigma_focal_px > 0.05 * min(c.fx, c.fy):
        raise ScenarioError(src, "camera.calibration_sigma_focal_px", f"must be at most 5 % of the smaller focal "
                            f"length, {0.05 * min(c.fx, c.fy):g} px, got {c.calibration_sigma_focal_px}")
    if c.calibration_sigma_baseline_m > 0.05 * c.baseline_m:
        raise ScenarioError(src, "camera.calibration_sigma_baseline_m", f"must be at most 5 % of baseline_m, "
                            f"{0.05 * c.baseline_m:g} m, got {c.calibration_sigma_baseline_m}")
    if lm.far_density_per_m > 0 and lm.far_max_range_m <= c.min_depth_m:
        raise ScenarioError(
            src,
            "landmarks.far_max_range_m",
            f"must be > camera.min_depth_m = {c.min_depth_m}, got {lm.far_max_range_m}",
        )
    for name in ("white_dof", "drift_dof"):
        dof = getattr(s.track_errors, name)
        if 0.0 < dof < 1.0:
            raise ScenarioError(src, f"track_errors.{name}", f"must be 0 (Gaussian) or at least 1, got {dof}")
    if c.max_range_m <= c.min_depth_m:
        raise ScenarioError(
            src, "camera.max_range_m", f"must be > min_depth_m = {c.min_depth_m}, got {c.max_range_m}"
        )
    if lm.mesh_file and s.mesh_path() is not None and not s.mesh_path().is_file():
        raise ScenarioError(src, "landmarks.mesh_file", f"no such mesh file: {s.mesh_path()}")
    limits.check_scenario(s, for_file=for_file)


def _check_pose_table(t: TrajectoryConfig, src: str) -> None:
    """kind 'poses': at least 2 rows, increasing times, frames within the table's span."""
    if len(t.poses) < 2:
        raise ScenarioError(src, "trajectory.poses", f"kind 'poses' needs at least 2 rows, got {len(t.poses)}")
    times = [row[0] for row in t.poses]
    if any(b <= a for a, b in itertools.pairwise(times)):
        raise ScenarioError(src, "trajectory.poses", "time stamps t_s must be strictly increasing")
    span = times[-1] - times[0]
    if t.n_frames != len(t.poses) and (t.n_frames - 1) / t.rate_hz > span * (1 + 1e-9):
        raise ScenarioError(
            src,
            "trajectory.n_frames",
            f"{t.n_frames} frames at {t.rate_hz:g} Hz last {(t.n_frames - 1) / t.rate_hz:g} s, longer than the "
            f"{span:g} s of trajectory.poses (or set n_frames = {len(t.poses)}, one frame per row)",
        )


def fields_markdown() -> str:
    """Markdown tables of every scenario field (the reference part of docs/scenarios.md)."""
    parts = [section_markdown(TopLevel, "")]
    parts += [section_markdown(cls, name) for name, cls in SECTIONS.items()]
    return "\n".join(parts)


def override(scenario: Scenario, **changes: object) -> Scenario:
    """A copy of ``scenario`` with fields replaced and re-validated.

    Keys are ``"section__field"`` (e.g. ``camera__noise_sigma_px=0.0``) or ``seed``; values
    use TOML types (lists for vectors). Raises :class:`ScenarioError` like a file would.
    """
    new = scenario
    for key, value in changes.items():
        if key == "seed":
            new = dataclasses.replace(
                new, seed=convert(new.source, "seed", fields(TopLevel)[0].metadata["spec"], value)
            )
            continue
        section, _, name = key.partition("__")
        if section not in SECTIONS:
            raise ScenarioError(new.source, key, f"unknown section (allowed: {', '.join(SECTIONS)})")
        cls_fields = {f.name: f for f in fields(SECTIONS[section])}
        if name not in cls_fields:
            raise ScenarioError(
                new.source, f"{section}.{name}", f"unknown field (allowed: {', '.join(cls_fields)})"
            )
        v = convert(new.source, f"{section}.{name}", cls_fields[name].metadata["spec"], value)
        new = dataclasses.replace(new, **{section: dataclasses.replace(getattr(new, section), **{name: v})})
    _check_cross_fields(new)
    return new


def noiseless(scenario: Scenario) -> Scenario:
    """``scenario`` with zero pixel and IMU noise, no outliers and no bias (exact data)."""
    zero3 = [0.0, 0.0, 0.0]
    return override(
        scenario,
        camera__noise_sigma_px=0.0,
        camera__outlier_fraction=0.0,
        imu__noise_sigma_v=zero3,
        imu__noise_sigma_w=zero3,
        imu__bias_v=zero3,
        imu__bias_w=zero3,
        imu__bias_walk_v=zero3,
        imu__bias_walk_w=zero3,
    )


DOCS_MARKER = "<!-- generated by: python -m simgen.scenario --update-docs docs/scenarios.md -->"


def update_docs(path: str | Path) -> None:
    """Replace everything after :data:`DOCS_MARKER` in ``path`` by :func:`fields_markdown`."""
    from visslam.io.atomic import atomic_write

    p = Path(path)
    text = p.read_text(encoding="utf-8")
    head = text.split(DOCS_MARKER)[0] if DOCS_MARKER in text else text.rstrip() + "\n\n"
    new = (head + DOCS_MARKER + "\n\n" + fields_markdown()).encode("utf-8")
    atomic_write(p, lambda fh: fh.write(new))


if __name__ == "__main__":  # field tables to stdout, or --update-docs FILE
    if len(sys.argv) == 3 and sys.argv[1] == "--update-docs":
        update_docs(sys.argv[2])
    else:
        sys.stdout.write(fields_markdown())
