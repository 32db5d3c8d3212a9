"""One rectified stereo pair and the left depth image, in memory.

Pixel ``(u, v)`` (column, row) is sampled at its centre ``u = column``, ``v = row``, on the ray
``K^-1 [u, v, 1]`` of the left optical frame; the right camera sits at ``+baseline`` along the
left camera's x axis with the same rotation, so both cameras share one set of ray directions.
Rays are scaled to optical z = 1, so the ray parameter of a hit is its depth.

Speed: each camera is cast in one embree call (it holds the GIL), then the image is cut into
row bands shaded on a small thread pool (numpy releases the GIL), with per-face quantities
gathered from tables holding one contiguous array per quantity.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from simgen.render import shade, texture
from simgen.render.raycast import MAX_RANGE_M, Raycaster, isolated_pixels

MIN_COS_INCIDENCE = 0.02  # grazing hits: cap the footprint stretch at 1 / this
BAND_RAYS = 60_000  # rays per band: a few hundred kB per array, cache-friendly


@dataclass(frozen=True)
class StereoRender:
    """A rendered pair before blur and noise.

    Attributes
    ----------
    left, right : (H, W) float32 grey in [0, 255]
    depth_m : (H, W) float64 optical-axis depth of the left view, 0 where no surface is hit
    right_depth_m : (H, W) float64 the same for the right view (its own optical axis)
    """

    left: NDArray[np.float64]
    right: NDArray[np.float64]
    depth_m: NDArray[np.float64]
    right_depth_m: NDArray[np.float64]


def pixel_rays(K: NDArray, width: int, height: int) -> NDArray[np.float64]:
    """(H * W, 3) rays ``K^-1 [u, v, 1]`` (z = 1) through pixel centres, row-major."""
    Kinv = np.linalg.inv(np.asarray(K, dtype=np.float64))
    u = np.arange(width, dtype=np.float64)
    v = np.arange(height, dtype=np.float64)[:, None]
    rays = np.empty((height, width, 3))
    for i in range(3):
        rays[..., i] = Kinv[i, 0] * u + (Kinv[i, 1] * v + Kinv[i, 2])
    return rays.reshape(-1, 3)


class StereoRenderer:
    """Renders stereo pairs of one scene with one rig; reuse it across frames.

    Parameters
    ----------
    caster : ray caster of the scene
    K : (3, 3) intrinsics of both cameras
    baseline_m : right camera offset along the left camera's x axis
    width, height : image size (px)
    texture_seed : seed of the procedural texture
    threads : worker threads for the bands (1 = render on the calling thread)
    """

    def __init__(
        self,
        caster: Raycaster,
        K: NDArray,
        baseline_m: float,
        width: int,
        height: int,
        texture_seed: int,
        threads: int = 1,
    ) -> None:
        sc = caster.scene
        self.caster = caster
        self.K = np.asarray(K, dtype=np.float64)
        self.fx = float(self.K[0, 0])
        self.baseline_m = float(baseline_m)
        self.width, self.height = int(width), int(height)
        rays = pixel_rays(self.K, width, height)
        self._rays_cam = np.ascontiguousarray(rays.T)  # (3, P)
        self._ray_len = np.linalg.norm(rays, axis=1).astype(np.float32)  # |d|: the same in every frame
        self.F = sc.n_faces
        self._origin = sc.origin_m
        # per-face tables, one contiguous array per quantity; row F is the ground, row F + 1
        # stands in for rays that hit nothing (masked out)
        normal = np.concatenate([sc.normal, [[0.0, 0.0, 1.0]]])
        a = np.concatenate([sc.axis_a, [[1.0, 0.0, 0.0]]])
        b = np.concatenate([sc.axis_b, [[0.0, 1.0, 0.0]]])
        self._n = np.ascontiguousarray(normal.T)  # (3, F + 2) float64: exact depth
        self._a32 = np.ascontiguousarray(a.T, dtype=np.float32)  # texture axes: float32 is plenty
        self._b32 = np.ascontiguousarray(b.T, dtype=np.float32)
        self._a, self._b = a, b
        self._offset = np.append(sc.offset_m, 0.0)
        self._n_sun = (normal @ shade.SUN_WORLD).astype(np.float32)
        key = np.append(sc.plane_key, np.uint64(0))
        self._salt = texture.plane_salts(key, texture_seed)  # (F + 2,)
        self._shift = texture.plane_shifts(self._salt)
        self._ground = sc.ground_z_m
        # small integer plane ids of the faces (last entry: no hit) for the crack search
        plane_index = np.unique(sc.plane_key[: self.F], return_inverse=True)[1]
        self._plane_id = np.append(plane_index, -1).astype(np.int32)
        self.recast = 0  # rays cast again in robust mode so far
        self._bands = [(s, min(s + BAND_RAYS, rays.shape[0])) for s in range(0, rays.shape[0], BAND_RAYS)]
        self._pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 else None

    def close(self) -> None:
        """Stop the worker threads."""
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> StereoRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def render(self, world_T_cam: NDArray) -> StereoRender:
        """The pair seen from the left camera pose ``world_T_cam`` (4, 4) (optical frame: x right,
        y down, z forward)."""
        T = np.asarray(world_T_cam, dtype=np.float64)
        R, c_left = T[:3, :3], T[:3, 3]
        centres = (c_left, c_left + self.baseline_m * R[:, 0])
        d = R @ self._rays_cam  # (3, P) world directions, optical z = 1
        d32 = d.astype(np.float32)
        d32_rows = np.ascontiguousarray(d32.T)  # (P, 3) for embree
        sky = shade.sky(d32[2], self._ray_len)
        P = d.shape[1]
        faces = [self._faces(c, d32_rows) for c in centres]  # embree holds the GIL: cast here
        grey = np.empty((2, P), dtype=np.float32)
        depth = np.empty((2, P))
        jobs = [(cam, s, e) for cam in range(2) for s, e in self._bands]

        def run(job: tuple[int, int, int]) -> None:
            cam, s, e = job
            g, t, hit = self._band(faces[cam][s:e], d[:, s:e], d32[:, s:e], centres[cam], self._ray_len[s:e])
            grey[cam, s:e] = np.where(hit, g, sky[s:e])
            depth[cam, s:e] = t

        if self._pool is None:
            for j in jobs:
                run(j)
        else:
            list(self._pool.map(run, jobs))
        shape = (self.height, self.width)
        return StereoRender(
            left=grey[0].reshape(shape),
            right=grey[1].reshape(shape),
            depth_m=depth[0].reshape(shape),
            right_depth_m=depth[1].reshape(shape),
        )

    def _faces(self, centre: NDArray, d32_rows: NDArray) -> NDArray[np.intp]:
        """(P,) first triangle of every pixel's ray (P, 3) from ``centre``, -1 for none; pixels
        that look like rays slipped through an edge are cast again, watertight."""
        P = d32_rows.shape[0]
        origins = np.broadcast_to(centre, (P, 3))
        face = self.caster.mesh_faces(origins, d32_rows)
        if not self.caster.watertight:
            again = isolated_pixels(self._plane_id[face].reshape(self.height, self.width))
            if again.size:
                face[again] = self.caster.mesh_faces(origins[again], d32_rows[again], robust=True)
                self.recast += int(again.size)
        return face

    def _band(
        self, face: NDArray, d: NDArray, d32: NDArray, centre: NDArray, length: NDArray
    ) -> tuple[NDArray[np.float32], NDArray[np.float64], NDArray[np.bool_]]:
        """Grey (Q,), depth (Q,) (0 = no hit) and hit mask (Q,) of rays ``d`` (3, Q) (float64 and
        float32 copies) from ``centre`` whose first triangles are ``face`` (Q,)."""
        on_mesh = face >= 0
        f = np.where(on_mesh, face, self.F + 1)
        dx, dy, dz = d
        n = self._n
        nd = n[0][f] * dx + n[1][f] * dy + n[2][f] * dz  # float64 from here to the depth
        num = (self._offset - centre @ n)[f]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / nd
            on_mesh &= t > 0  # embree (float32) and the exact plane disagree only at grazing hits
        t = np.where(on_mesh, t, np.inf)
        if self._ground is not None:  # the analytic ground (face F) where it is nearer
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = (self._ground - centre[2]) / dz
            g = (tg > 0) & (tg < t) & (tg * length <= MAX_RANGE_M)
            t = np.where(g, tg, t)
            f = np.where(g, self.F, f)
            nd = np.where(g, dz, nd)
        hit = t < np.inf
        t = np.where(hit, t, 0.0)
        # texture and light in float32, in coordinates relative to the scene origin
        t32 = t.astype(np.float32)
        x, y, z = d32
        a, b = self._a32, self._b32
        rel = centre - self._origin
        u_m = (rel @ self._a.T).astype(np.float32)[f] + t32 * (a[0][f] * x + a[1][f] * y + a[2][f] * z)
        v_m = (rel @ self._b.T).astype(np.float32)[f] + t32 * (b[0][f] * x + b[1][f] * y + b[2][f] * z)
        # footprint: pixel size at the hit, stretched by 1 / |cos incidence| (capped)
        nd32 = nd.astype(np.float32)
        cos = np.abs(nd32) / length
        np.maximum(cos, np.float32(MIN_COS_INCIDENCE), out=cos)
        footprint = t32 * length / (np.float32(self.fx) * cos)
        n_sun = self._n_sun[f]
        cos_sun = np.where(nd32 > 0, -n_sun, n_sun)  # the side the ray sees (two-sided faces)
        alb = texture.albedo(u_m, v_m, self._salt[f], self._shift[f], footprint)
        return shade.lambert(alb, cos_sun), t, hit


def render_pair(
    caster: Raycaster,
    world_T_cam: NDArray,
    K: NDArray,
    baseline_m: float,
    width: int,
    height: int,
    texture_seed: int,
    threads: int = 1,
) -> StereoRender:
    """One pair from ``world_T_cam`` (4, 4) (a one-off :class:`StereoRenderer`)."""
    with StereoRenderer(caster, K, baseline_m, width, height, texture_seed, threads) as r:
        return r.render(world_T_cam)
