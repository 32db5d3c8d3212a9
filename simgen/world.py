"""The static world: landmark positions and the scene mesh that can hide them.

Landmarks are the union of (a) random points in a corridor along the path, (a') optional
far scenery in a wide band with its own visibility range, (b) points sampled on the scene
mesh surface (built-in urban canyon and/or a user mesh file) and (c) fixed points from
the scenario. Only the map random stream is used here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from simgen import limits, trajectory
from simgen.errors import ScenarioError
from simgen.scenario import LandmarksConfig, Scenario

_STRETCH_M = 20.0  # corridor density varies between stretches of this length


@dataclass(frozen=True)
class World:
    """Landmarks and occluders.

    Attributes
    ----------
    m_world : (L, 3) physical landmark positions
    mesh : the scene mesh (occluder and surface of sampled points), or None
    footprints : (B, 4, 2) corners of the urban-canyon buildings seen from above (for previews)
    range_m : (L,) distance from the left camera within which each landmark can be seen
        (``camera.max_range_m``, or ``landmarks.far_max_range_m`` for far scenery)
    """

    m_world: NDArray[np.float64]
    mesh: trimesh.Trimesh | None
    footprints: NDArray[np.float64]
    range_m: NDArray[np.float64]


def path_polyline(world_T_imu: NDArray, extend_m: float) -> NDArray[np.float64]:
    """(K, 3) IMU positions without repeats (stops), extended straight by ``extend_m`` at both ends."""
    p = world_T_imu[:, :3, 3]
    keep = np.concatenate([[True], np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-3])
    p = p[keep]
    if p.shape[0] == 1:  # a vehicle that never moves: extend along its heading
        fwd = world_T_imu[0, :3, 0]
        p = np.vstack([p, p + fwd])
    if extend_m > 0:
        d0 = _unit(p[0] - p[1])
        d1 = _unit(p[-1] - p[-2])
        p = np.vstack([p[0] + extend_m * d0, p, p[-1] + extend_m * d1])
    return p


def _unit(v: NDArray) -> NDArray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _frames_along(path: NDArray, s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Point (n, 3), unit tangent (n, 3) and horizontal left normal (n, 3) at arc lengths ``s``."""
    return _PathFrames(path)(s)


class _PathFrames:
    """:func:`_frames_along` with the polyline's segments computed once (for many calls)."""

    def __init__(self, path: NDArray) -> None:
        self.path = path
        self.seg = path[1:] - path[:-1]
        self.seg_len = np.linalg.norm(self.seg, axis=1)
        self.arc = np.concatenate([[0.0], np.cumsum(self.seg_len)])

    def __call__(self, s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        path, seg, seg_len, arc = self.path, self.seg, self.seg_len, self.arc
        i = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(seg) - 1)
        frac = ((s - arc[i]) / np.maximum(seg_len[i], 1e-12))[:, None]
        point = path[i] + frac * seg[i]
        tangent = _unit(seg[i])
        left = _unit(np.stack([-tangent[:, 1], tangent[:, 0], np.zeros(len(s))], axis=1))
        return point, tangent, left


def path_length(path: NDArray) -> float:
    """Length in metres of the polyline ``path`` (K, 3)."""
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)))


def corridor_points(path: NDArray, cfg: LandmarksConfig, rng: np.random.Generator) -> NDArray[np.float64]:
    """(L, 3) points at uniform arc length within 20 m stretches (whose densities vary by
    ``density_variation``), random side, lateral distance and height."""
    return band_points(
        path, cfg.corridor_density_per_m, cfg.lateral_m, cfg.height_m, cfg.density_variation, rng
    )


def far_points(path: NDArray, cfg: LandmarksConfig, rng: np.random.Generator) -> NDArray[np.float64]:
    """(L, 3) far-scenery points: the wide band ``far_lateral_m``, ``far_height_m``, uniform density."""
    return band_points(path, cfg.far_density_per_m, cfg.far_lateral_m, cfg.far_height_m, 0.0, rng)


def band_points(
    path: NDArray,
    density_per_m: float,
    lateral_m: tuple[float, float],
    height_m: tuple[float, float],
    variation: float,
    rng: np.random.Generator,
) -> NDArray[np.float64]:
    """(L, 3) random points along ``path`` (K, 3): ``density_per_m`` per metre on average, at
    uniform arc length within 20 m stretches whose densities are Gamma(mean 1, CV
    ``variation``) factors, random side, lateral distance in ``lateral_m`` and height in
    ``height_m`` (both uniform)."""
    L = path_length(path)
    if density_per_m <= 0 or L <= 0:
        return np.zeros((0, 3))
    edges = np.linspace(0.0, L, max(1, int(np.ceil(L / _STRETCH_M))) + 1)
    factor = np.ones(len(edges) - 1)
    if variation > 0:
        shape = 1.0 / variation**2  # Gamma(k, 1/k): mean 1, CV 1/sqrt(k)
        factor = rng.gamma(shape, 1.0 / shape, len(factor))
    counts = rng.poisson(density_per_m * np.diff(edges) * factor)
    n = int(counts.sum())
    s = rng.uniform(np.repeat(edges[:-1], counts), np.repeat(edges[1:], counts))
    side = rng.choice([-1.0, 1.0], n)
    lateral = rng.uniform(*lateral_m, n) * side
    height = rng.uniform(*height_m, n)
    point, _, left = _frames_along(path, s)
    return point + lateral[:, None] * left + height[:, None] * np.array([0.0, 0.0, 1.0])


def urban_canyon(
    path: NDArray, cfg: LandmarksConfig, rng: np.random.Generator
) -> tuple[trimesh.Trimesh, NDArray]:
    """Box buildings of random size along both sides of the path plus a road-strip ground.

    Buildings whose footprint comes closer than half the setback to any path point are
    dropped, so the road stays free on the inside of turns and at crossings.

    Returns
    -------
    mesh : the buildings and ground in one mesh
    footprints : (B, 4, 2) building corners seen from above
    """
    L = path_length(path)
    boxes, footprints = [], []
    path_xy = path[:, :2]
    along = _PathFrames(path)
    near_path = cKDTree(path_xy)  # the clearance test looks only at path points near a box
    for side in (1.0, -1.0):
        s = rng.uniform(0.0, cfg.building_gap_m[1])
        while s < L:
            length = rng.uniform(*cfg.building_length_m)
            depth = rng.uniform(*cfg.building_depth_m)
            height = rng.uniform(*cfg.building_height_m)
            centre_s = s + length / 2
            s += length + rng.uniform(*cfg.building_gap_m)
            if centre_s > L:
                break
            point, tangent, left = along(np.array([centre_s]))
            t_xy = _unit(tangent[0, :2])
            n_xy = left[0, :2]
            c_xy = point[0, :2] + side * (cfg.setback_m + depth / 2) * n_xy
            # path points in the box frame: keep the box only if the road stays clear of it;
            # a point inside the clearance box lies within its half diagonal (plus round-off)
            reach = np.hypot(length / 2 + cfg.setback_m / 2, depth / 2 + cfg.setback_m / 2)
            close = near_path.query_ball_point(c_xy, r=reach * (1 + 1e-9) + 1e-9)
            rel = path_xy[np.sort(np.asarray(close, dtype=np.int64))] - c_xy
            a, b = np.abs(rel @ t_xy), np.abs(rel @ n_xy)
            if np.any((a < length / 2 + cfg.setback_m / 2) & (b < depth / 2 + cfg.setback_m / 2)):
                continue
            T = np.eye(4)
            T[:2, 0], T[:2, 1] = t_xy, n_xy
            T[:3, 3] = [c_xy[0], c_xy[1], cfg.ground_z_m + height / 2]
            boxes.append(trimesh.creation.box(extents=(length, depth, height), transform=T))
            corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, depth / 2]
            footprints.append(c_xy + corners[:, :1] * t_xy + corners[:, 1:] * n_xy)
    meshes = boxes + [road_strip(path, cfg.setback_m, cfg.ground_z_m)]
    return trimesh.util.concatenate(meshes), np.array(footprints).reshape(-1, 4, 2)


def road_strip(path: NDArray, half_width: float, z: float) -> trimesh.Trimesh:
    """A flat ground ribbon of half width ``half_width`` following the path at height ``z``."""
    _, _tangent, left = _frames_along(
        path, np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    )
    centre = path.copy()
    centre[:, 2] = z
    verts = np.concatenate([centre + half_width * left, centre - half_width * left])
    K = path.shape[0]
    i = np.arange(K - 1)
    faces = np.concatenate([np.stack([i, i + K, i + 1], axis=1), np.stack([i + 1, i + K, i + K + 1], axis=1)])
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


def user_mesh(path: Path, cfg: LandmarksConfig, source: str) -> trimesh.Trimesh:
    """Load a mesh file (obj, ply, stl, glb; scenes are flattened), scaled and translated."""
    try:
        loaded = trimesh.load(str(path), force="mesh")
    except Exception as exc:  # noqa: BLE001 - trimesh raises many types for unreadable files
        raise ScenarioError(source, "landmarks.mesh_file", f"cannot load mesh {path} ({exc})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ScenarioError(source, "landmarks.mesh_file", f"{path} holds no triangles")
    mesh = loaded.copy()
    mesh.apply_scale(cfg.mesh_scale)
    mesh.apply_translation(cfg.mesh_translation_m)
    return mesh


def sampled_face_area(mesh: trimesh.Trimesh) -> NDArray[np.float64]:
    """(F,) area of each face that does not face down (others get 0): where points go."""
    up = mesh.face_normals[:, 2] > -0.5
    return mesh.area_faces * up


def surface_points(
    mesh: trimesh.Trimesh, density_per_m2: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """(L, 3) points uniform over the area of the faces that do not face down."""
    area = sampled_face_area(mesh)
    total = float(area.sum())
    n = int(rng.poisson(density_per_m2 * total)) if density_per_m2 > 0 and total > 0 else 0
    if n == 0:
        return np.zeros((0, 3))
    points, _ = trimesh.sample.sample_surface(mesh, n, face_weight=area, seed=rng)
    return np.asarray(points, dtype=np.float64)


def build_world(scenario: Scenario, world_T_imu: NDArray, rng: np.random.Generator) -> World:
    """Landmarks and scene mesh of ``scenario`` around the trajectory (N, 4, 4).

    On a closed path driven more than ``landmarks.world_laps`` times the world follows the
    first laps only and later laps revisit it, so its size (and the cost of each frame)
    stops growing with N."""
    cfg = scenario.landmarks
    n = trajectory.world_frames(scenario.trajectory, world_T_imu, cfg.world_laps)
    path = path_polyline(world_T_imu[:n], cfg.extend_m)
    near = corridor_points(path, cfg, rng)
    far = far_points(path, cfg, rng)
    parts = [near, far]
    meshes, footprints = [], np.zeros((0, 4, 2))
    if cfg.urban_canyon:
        canyon, footprints = urban_canyon(path, cfg, rng)
        meshes.append(canyon)
    mesh_path = scenario.mesh_path()
    if mesh_path is not None:
        meshes.append(user_mesh(mesh_path, cfg, scenario.source))
    mesh = trimesh.util.concatenate(meshes) if meshes else None
    if mesh is not None:
        area = float(sampled_face_area(mesh).sum())
        limits.check_mesh_landmarks(scenario.source, cfg.surface_density_per_m2, area)
        parts.append(surface_points(mesh, cfg.surface_density_per_m2, rng))
    if cfg.points_m:
        parts.append(np.array(cfg.points_m, dtype=np.float64))
    m_world = np.concatenate(parts, axis=0)
    range_m = np.full(m_world.shape[0], scenario.camera.max_range_m)
    range_m[near.shape[0] : near.shape[0] + far.shape[0]] = cfg.far_max_range_m
    return World(m_world=m_world, mesh=mesh, footprints=footprints, range_m=range_m)
