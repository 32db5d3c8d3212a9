"""The rendered world: triangles with one texture frame per face, plus an infinite ground plane.

Each face carries its plane (unit normal ``n`` and offset ``d`` with ``n . p = d``), an
orthonormal 2-D frame ``(a, b)`` in that plane for the texture, and a key hashed from the plane
itself, so coplanar faces (the two triangles of a facade, the road strip lying on the ground)
get one continuous texture. The ground is analytic, not triangles: exact and unbounded.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

from simgen.scenario import Scenario
from simgen.world import World

GROUND_CLEARANCE_M = 1.5  # without a canyon, the ground stays at least this far below every camera
_MIN_AREA_M2 = 1e-10
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)


def mix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """The splitmix64 finalizer: a bijective scramble of (P,) uint64 (wrapping arithmetic)."""
    x = x ^ (x >> np.uint64(30))
    x = x * _M1
    x = x ^ (x >> np.uint64(27))
    x = x * _M2
    return x ^ (x >> np.uint64(31))


@dataclass(frozen=True)
class RenderScene:
    """Geometry to ray cast and its texture frames.

    Attributes
    ----------
    mesh : the F triangles (degenerate faces removed), or None
    normal : (F + 1, 3) unit normal of each face, sign fixed so its largest component is
        positive; row F is the ground's
    offset_m : (F + 1,) plane offset: ``normal . p = offset_m`` on the face
    axis_a, axis_b : (F + 1, 3) orthonormal texture axes in the face's plane
    plane_key : (F + 1,) uint64 hash of the face's plane
    ground_z_m : height of the horizontal ground plane (row F), or None for no ground
    origin_m : (3,) a point near the geometry (the mesh's bounding-box centre): float32 ray
        casting and texture coordinates are taken relative to it, where float32 is precise
    """

    mesh: trimesh.Trimesh | None
    normal: NDArray[np.float64]
    offset_m: NDArray[np.float64]
    axis_a: NDArray[np.float64]
    axis_b: NDArray[np.float64]
    plane_key: NDArray[np.uint64]
    ground_z_m: float | None
    origin_m: NDArray[np.float64]

    @property
    def n_faces(self) -> int:
        """F, the number of triangles (the ground is face F)."""
        return int(self.normal.shape[0]) - 1


def canonical_planes(normal: NDArray, point: NDArray) -> tuple[NDArray, NDArray]:
    """Unit normals (F, 3) flipped so the largest-magnitude component is positive, and offsets
    (F,) of the planes through ``point`` (F, 3): one representation per plane."""
    n = normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    dominant = np.take_along_axis(n, np.argmax(np.abs(n), axis=1)[:, None], axis=1)
    n = n * np.where(dominant < 0, -1.0, 1.0)
    return n, np.einsum("fi,fi->f", n, point)


def texture_axes(normal: NDArray) -> tuple[NDArray, NDArray]:
    """Orthonormal axes (F, 3), (F, 3) in each plane: for walls ``a`` is horizontal and ``b``
    points up; for floors and roofs they follow world y and x."""
    ref = np.where(np.abs(normal[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(ref, normal)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return a, np.cross(normal, a)


def plane_keys(normal: NDArray, offset_m: NDArray) -> NDArray[np.uint64]:
    """(F,) uint64 hashes of planes (normals to 1e-4, offsets to 1 mm): coplanar faces agree."""
    q = np.concatenate([np.round(normal * 1e4), np.round(offset_m * 1e3)[:, None]], axis=1).astype(np.int64)
    h = np.zeros(q.shape[0], dtype=np.uint64)
    for c in range(4):
        h = mix64(h ^ q[:, c].view(np.uint64))
    return h


def scene_from_meshes(meshes: list[trimesh.Trimesh], ground_z_m: float | None) -> RenderScene:
    """A :class:`RenderScene` of the union of ``meshes`` and an optional ground at ``ground_z_m``.

    Degenerate faces are dropped, and so are faces lying in the ground plane (the urban
    canyon's road strip): the analytic ground shows the same texture there, and fewer
    triangles make every ray cheaper."""
    ground_n = np.array([[0.0, 0.0, 1.0]])
    ground_d = np.array([0.0 if ground_z_m is None else float(ground_z_m)])
    ground_key = plane_keys(ground_n, ground_d)[0]
    mesh, normal, offset = None, np.zeros((0, 3)), np.zeros(0)
    if meshes:
        joined = trimesh.util.concatenate(meshes) if len(meshes) > 1 else meshes[0]
        v = np.asarray(joined.vertices, dtype=np.float64)
        f = np.asarray(joined.faces, dtype=np.int64)
        raw = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        keep = 0.5 * np.linalg.norm(raw, axis=1) > _MIN_AREA_M2
        n, d = canonical_planes(raw[keep], v[f[keep, 0]])
        on_ground = plane_keys(n, d) == ground_key if ground_z_m is not None else np.zeros(len(d), bool)
        if np.any(~on_ground):
            mesh = trimesh.Trimesh(vertices=v, faces=f[keep][~on_ground], process=False)
            normal, offset = n[~on_ground], d[~on_ground]
    normal, offset = np.concatenate([normal, ground_n]), np.concatenate([offset, ground_d])
    a, b = texture_axes(normal)
    return RenderScene(
        mesh=mesh,
        normal=normal,
        offset_m=offset,
        axis_a=a,
        axis_b=b,
        plane_key=plane_keys(normal, offset),
        ground_z_m=None if ground_z_m is None else float(ground_z_m),
        origin_m=np.zeros(3) if mesh is None else 0.5 * (mesh.bounds[0] + mesh.bounds[1]),
    )


def ground_height(scenario: Scenario, world_T_cam: NDArray) -> float:
    """The ground of a scenario: ``landmarks.ground_z_m`` when the urban canyon stands on it or
    every camera (N, 4, 4) is at least ``GROUND_CLEARANCE_M`` above it, else that far below the
    lowest camera (a flight that dips below the default ground height)."""
    z = scenario.landmarks.ground_z_m
    if scenario.landmarks.urban_canyon:
        return float(z)
    return float(min(z, world_T_cam[:, 2, 3].min() - GROUND_CLEARANCE_M))


def scenario_scene(scenario: Scenario, world: World, world_T_cam: NDArray) -> RenderScene:
    """The scene of a scenario: its scene mesh (urban canyon, user mesh) and the ground."""
    meshes = [world.mesh] if world.mesh is not None else []
    return scene_from_meshes(meshes, ground_height(scenario, world_T_cam))
