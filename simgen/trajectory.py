"""Ground-truth time stamps and IMU poses ``world_T_imu`` for each trajectory kind.

IMU frame: x forward, y left, z up; world z is up. Planar kinds keep z = 0 and turn
about z only, unless ``hill_amplitude_m`` puts them on rolling terrain (height along the
distance driven, pitching with the slope); ``helix`` moves in 3-D with roll and pitch so all
six twist axes are excited. Twists are derived from these poses afterwards (see :mod:`simgen.twists`),
so the poses are the truth and need not come from integrating a model.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from simgen.scenario import TrajectoryConfig

_DENSE_STEP_M = 0.05  # spacing of the dense polyline that defines path curves


def timestamps(cfg: TrajectoryConfig, rng: np.random.Generator) -> NDArray[np.float64]:
    """(N,) frame times at ``rate_hz`` with optional clipped Gaussian jitter (strictly increasing)."""
    if cfg.kind == "poses" and cfg.n_frames == len(cfg.poses):  # the table's own stamps
        table_t = np.array([row[0] for row in cfg.poses], dtype=np.float64)
        return cfg.start_time_s + table_t
    if cfg.kind == "poses":  # frames at rate_hz from the first row's time
        start = cfg.start_time_s + cfg.poses[0][0]
        return start + np.arange(cfg.n_frames, dtype=np.float64) / cfg.rate_hz
    dt = 1.0 / cfg.rate_hz
    k = np.arange(cfg.n_frames, dtype=np.float64)
    jitter = np.zeros(cfg.n_frames)
    if cfg.timestamp_jitter_s > 0:
        # +-0.3 dt keeps consecutive stamps at least 0.4 dt apart
        jitter = np.clip(rng.normal(0.0, cfg.timestamp_jitter_s, cfg.n_frames), -0.3 * dt, 0.3 * dt)
    return cfg.start_time_s + k * dt + jitter


def poses(cfg: TrajectoryConfig, t_s: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    """(N, 4, 4) ``world_T_imu`` at times ``t_s`` (N,) for ``cfg.kind``."""
    rel = t_s - t_s[0]
    if cfg.kind == "helix":
        return _helix(cfg, rel)
    if cfg.kind == "poses":
        return table_poses(cfg, t_s)
    if cfg.kind == "drive":
        x, y, yaw, s = _drive(cfg, rel, rng)
    else:
        curve, closed = _curve(cfg)
        s = cfg.speed_mps * rel
        x, y, yaw = _follow(curve, closed, s)
    if cfg.hill_amplitude_m > 0:
        return hilly_poses(x, y, yaw, s, cfg)
    return planar_poses(x, y, yaw)


def table_poses(cfg: TrajectoryConfig, t_s: NDArray) -> NDArray[np.float64]:
    """(N, 4, 4) poses of kind ``poses`` at times ``t_s`` (N,): the table's rows where a time is a
    row's, in between a cubic spline (not-a-knot) of position and unwrapped roll, pitch, yaw."""
    table = np.array(cfg.poses, dtype=np.float64)
    t_rows = cfg.start_time_s + table[:, 0]
    values = table[:, 1:].copy()
    values[:, 3:] = np.unwrap(values[:, 3:], axis=0)
    if t_s.shape[0] == t_rows.shape[0] and np.array_equal(t_s, t_rows):
        at = values  # one frame per row: exactly the table (no round-off of a spline)
    elif t_rows.shape[0] == 2:
        at = np.stack([np.interp(t_s, t_rows, values[:, i]) for i in range(6)], axis=1)
    else:
        at = CubicSpline(t_rows, values, axis=0)(np.clip(t_s, t_rows[0], t_rows[-1]))
    return pose_matrices(at[:, :3], at[:, 5], at[:, 4], at[:, 3])


def hill_wavelength_m(cfg: TrajectoryConfig) -> float:
    """The terrain's wavelength: ``hill_wavelength_m``, on a closed path the nearest that puts a
    whole number of hills in a lap."""
    lap = lap_length_m(cfg)
    if lap is None:
        return cfg.hill_wavelength_m
    return lap / max(1, round(lap / cfg.hill_wavelength_m))


def hilly_poses(x: NDArray, y: NDArray, yaw: NDArray, s: NDArray, cfg: TrajectoryConfig) -> NDArray[np.float64]:
    """(N, 4, 4) poses of a ground vehicle on rolling terrain ``z = A sin(2 pi s / L)`` at the
    distances driven ``s`` (N,): heading ``yaw``, nose along the slope (pitch ``-atan(dz/ds)``
    in ``Rz(yaw) Ry(pitch)``), no roll."""
    A, L = cfg.hill_amplitude_m, hill_wavelength_m(cfg)
    phase = 2 * np.pi * s / L
    z = A * np.sin(phase)
    pitch = -np.arctan(A * 2 * np.pi / L * np.cos(phase))  # nose up (negative) when climbing
    return pose_matrices(np.stack([x, y, z], axis=1), yaw, pitch, np.zeros_like(x))


def lap_length_m(cfg: TrajectoryConfig) -> float | None:
    """Length of one lap of a closed path (loop, figure8, closed waypoints), else None."""
    if cfg.kind in ("loop", "figure8") or (cfg.kind == "waypoints" and cfg.closed):
        curve, _ = _curve(cfg)
        return float(np.sum(np.linalg.norm(np.diff(curve, axis=0), axis=1)))
    return None


def world_frames(cfg: TrajectoryConfig, world_T_imu: NDArray, laps: int) -> int:
    """How many leading poses (N, 4, 4) the world is built along: all, except on a closed
    path driven more than ``laps`` times, where only those within the first ``laps`` laps
    (by the distance between consecutive positions)."""
    lap = lap_length_m(cfg)
    N = world_T_imu.shape[0]
    if lap is None or N < 2:
        return int(N)
    step = np.linalg.norm(np.diff(world_T_imu[:, :3, 3], axis=0), axis=1)
    driven = np.concatenate([[0.0], np.cumsum(step)])
    return max(2, int(np.count_nonzero(driven <= laps * lap)))


def planar_poses(x: NDArray, y: NDArray, yaw: NDArray) -> NDArray[np.float64]:
    """(N, 4, 4) poses at ``(x, y, 0)`` turned by ``yaw`` about world z; inputs (N,)."""
    return pose_matrices(np.stack([x, y, np.zeros_like(x)], axis=1), yaw, np.zeros_like(x), np.zeros_like(x))


def pose_matrices(p: NDArray, yaw: NDArray, pitch: NDArray, roll: NDArray) -> NDArray[np.float64]:
    """(N, 4, 4) poses from positions (N, 3) and ``R = Rz(yaw) Ry(pitch) Rx(roll)`` angles (N,)."""
    cy, sy, cp, sp, cr, sr = (
        np.cos(yaw),
        np.sin(yaw),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(roll),
        np.sin(roll),
    )
    T = np.zeros((p.shape[0], 4, 4))
    T[:, 0, 0] = cy * cp
    T[:, 0, 1] = cy * sp * sr - sy * cr
    T[:, 0, 2] = cy * sp * cr + sy * sr
    T[:, 1, 0] = sy * cp
    T[:, 1, 1] = sy * sp * sr + cy * cr
    T[:, 1, 2] = sy * sp * cr - cy * sr
    T[:, 2, 0] = -sp
    T[:, 2, 1] = cp * sr
    T[:, 2, 2] = cp * cr
    T[:, :3, 3] = p
    T[:, 3, 3] = 1.0
    return T


# ------------------------------------------------------------------ drive


def drive_profile(cfg: TrajectoryConfig, duration_s: float, rng: np.random.Generator) -> NDArray[np.float64]:
    """(K, 3) knots ``[t_s, speed_mps, yaw_rate_rps]``: the scenario's, or a random one of
    straights (exponential length), optional stops and smooth turns of random sign."""
    if cfg.profile:
        return np.array(cfg.profile, dtype=np.float64)
    v, ramp = cfg.speed_mps, min(1.0, 0.25 * cfg.turn_duration_s)
    knots = [(0.0, v, 0.0)]
    t = 0.0
    while t < duration_s:
        t += max(2.0, rng.exponential(cfg.mean_straight_s))
        knots.append((t, v, 0.0))
        if rng.random() < cfg.stop_probability:
            brake = max(1.0, v / 3.0)  # about 3 m/s^2
            knots += [
                (t + brake, 0.0, 0.0),
                (t + brake + cfg.stop_duration_s, 0.0, 0.0),
                (t + 2 * brake + cfg.stop_duration_s, v, 0.0),
            ]
            t += 2 * brake + cfg.stop_duration_s
        rate = cfg.turn_rate_rps * rng.uniform(0.6, 1.0) * rng.choice([-1.0, 1.0])
        knots += [
            (t + ramp, v, rate),
            (t + cfg.turn_duration_s - ramp, v, rate),
            (t + cfg.turn_duration_s, v, 0.0),
        ]
        t += cfg.turn_duration_s
    return np.array(knots, dtype=np.float64)


def _drive(
    cfg: TrajectoryConfig, rel: NDArray, rng: np.random.Generator
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Integrate the unicycle ``x' = v cos(yaw), y' = v sin(yaw), yaw' = w`` on a fine grid;
    returns x, y, yaw and the distance driven at the times ``rel``."""
    knots = drive_profile(cfg, float(rel[-1]), rng)
    n_fine = int(np.ceil(rel[-1] * cfg.rate_hz * 20)) + 2
    tf = np.linspace(0.0, rel[-1], n_fine)
    v = np.interp(tf, knots[:, 0], knots[:, 1])
    w = np.interp(tf, knots[:, 0], knots[:, 2])
    dt = np.diff(tf)
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)])
    yaw_mid = 0.5 * (yaw[1:] + yaw[:-1])
    v_mid = 0.5 * (v[1:] + v[:-1])
    x = np.concatenate([[0.0], np.cumsum(v_mid * np.cos(yaw_mid) * dt)])
    y = np.concatenate([[0.0], np.cumsum(v_mid * np.sin(yaw_mid) * dt)])
    s = np.concatenate([[0.0], np.cumsum(v_mid * dt)])
    return np.interp(rel, tf, x), np.interp(rel, tf, y), np.interp(rel, tf, yaw), np.interp(rel, tf, s)


# ------------------------------------------------------------------ curves


def _curve(cfg: TrajectoryConfig) -> tuple[NDArray[np.float64], bool]:
    """Dense (K, 2) polyline of the path and whether it is closed."""
    if cfg.kind == "loop":
        return _rounded_block(cfg.block_length_m, cfg.block_width_m, cfg.corner_radius_m), True
    if cfg.kind == "figure8":
        R = cfg.lobe_radius_m
        th = np.linspace(0.0, 2 * np.pi, int(np.ceil(12 * R / _DENSE_STEP_M)) + 1)
        # lemniscate of Gerono: smooth curvature, crosses itself at the origin
        return np.stack([2 * R * np.sin(th), R * np.sin(2 * th)], axis=1), True
    pts = np.array(cfg.waypoints_m, dtype=np.float64)
    if cfg.closed:
        pts = np.vstack([pts, pts[:1]])
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    keep = np.concatenate([[True], np.diff(chord) > 1e-9])
    pts, chord = pts[keep], chord[keep]
    spline = CubicSpline(chord, pts, bc_type="periodic" if cfg.closed else "natural")
    s = np.linspace(0.0, chord[-1], int(np.ceil(2 * chord[-1] / _DENSE_STEP_M)) + 2)
    return spline(s), cfg.closed


def _rounded_block(length: float, width: float, r: float) -> NDArray[np.float64]:
    """Counter-clockwise rounded rectangle centred at ``(0, width/2)``, starting at the
    origin heading +x."""
    a, b = length / 2 - r, width / 2 - r
    pieces = []

    def line(p0: tuple[float, float], p1: tuple[float, float]) -> None:
        n = max(2, int(np.ceil(np.hypot(p1[0] - p0[0], p1[1] - p0[1]) / _DENSE_STEP_M)) + 1)
        pieces.append(np.linspace(p0, p1, n)[:-1])

    def arc(cx: float, cy: float, a0: float) -> None:
        n = max(4, int(np.ceil(0.5 * np.pi * r / _DENSE_STEP_M)) + 1)
        ang = np.linspace(a0, a0 + 0.5 * np.pi, n)[:-1]
        pieces.append(np.stack([cx + r * np.cos(ang), cy + r * np.sin(ang)], axis=1))

    line((0.0, -b - r), (a, -b - r))
    arc(a, -b, -0.5 * np.pi)
    line((a + r, -b), (a + r, b))
    arc(a, b, 0.0)
    line((a, b + r), (-a, b + r))
    arc(-a, b, 0.5 * np.pi)
    line((-a - r, b), (-a - r, -b))
    arc(-a, -b, np.pi)
    line((-a, -b - r), (0.0, -b - r))
    pts = np.vstack(pieces + [np.array([[0.0, -b - r]])])
    return pts + np.array([0.0, b + r])


def _follow(curve: NDArray, closed: bool, s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Position and heading at arc lengths ``s`` (N,) along a dense polyline (K, 2);
    wraps around closed curves, stops at the end of open ones."""
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    tangent = np.gradient(curve, arc, axis=0)
    heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    s = np.mod(s, arc[-1]) if closed else np.clip(s, 0.0, arc[-1])
    return np.interp(s, arc, curve[:, 0]), np.interp(s, arc, curve[:, 1]), np.interp(s, arc, heading)


def _helix(cfg: TrajectoryConfig, rel: NDArray) -> NDArray[np.float64]:
    """A climbing circle (starts at the origin heading +x) with roll and pitch oscillations."""
    R, v = cfg.helix_radius_m, cfg.speed_mps
    th = v / R * rel
    p = np.stack(
        [R * np.sin(th), R * (1.0 - np.cos(th)), cfg.start_height_m + cfg.climb_rate_mps * rel], axis=1
    )
    phase = 2 * np.pi * rel / cfg.attitude_period_s
    pitch = -np.arctan2(cfg.climb_rate_mps, v) + cfg.pitch_amplitude_rad * np.sin(phase)
    roll = cfg.roll_amplitude_rad * np.sin(phase + np.pi / 3)
    return pose_matrices(p, th, pitch, roll)
