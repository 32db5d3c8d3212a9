"""One rectified stereo pair and the left depth image, in memory.

Pixel ``(u, v)`` (column, row) is sampled at its centre ``u = column``, ``v = row``, on the ray
``K^-1 [u, v, 1]`` of the left optical frame; the right camera sits at ``+baseline`` along the
left camera's x axis with the same rotation, so both cameras share one set of ray directions.
Rays are scaled to optical z = 1, so the ray parameter of a hit is its depth.

Speed: the image is cut into row bands; each band of each camera is cast and shaded on a small
thread pool (embree and numpy release the GIL), with per-face quantities gathered from
column-major tables (one contiguous array per quantity).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from simgen.render import shade, texture
from simgen.render.raycast import MAX_RANGE_M, Raycaster
from simgen.render.scene import texture_axes

MIN_COS_INCIDENCE = 0.02  # grazing hits: cap the footprint stretch at 1 / this
BAND_RAYS = 60_000  # rays per band: a few hundred kB per array, cache-friendly


@dataclass(frozen=True)
class StereoRender:
    """A rendered pair before blur and noise.

    Attributes
    ----------
    left, right : (H, W) float64 grey in [0, 255]
    depth_m : (H, W) float64 optical-axis depth of the left view, 0 where no surface is hit
    right_depth_m : (H, W) float64 the same for the right view (its own optical axis)
    """

    left: NDArray[np.float64]
    right: NDArray[np.float64]
    depth_m: NDArray[np.float64]
    right_depth_m: NDArray[np.float64]


def pixel_rays(K: NDArray, width: int, height: int) -> NDArray[np.float64]:
    """(H * W, 3) rays ``K^-1 [u, v, 1]`` (z = 1) through pixel centres, row-major."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    uv1 = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    return uv1 @ np.linalg.inv(np.asarray(K, dtype=np.float64)).T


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
        threads: int = 2,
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
        miss = np.array([[0.0, 0.0, 1.0]])  # row F + 1: rays that hit nothing (masked later)
        normal = np.concatenate([sc.normal, miss])
        a, b = texture_axes(normal)
        a[: self.F + 1], b[: self.F + 1] = sc.axis_a, sc.axis_b
        self._n, self._a, self._b = (np.ascontiguousarray(x.T) for x in (normal, a, b))  # (3, F + 2)
        self._offset = np.append(sc.offset_m, 0.0)
        self._n_sun = normal @ shade.SUN_WORLD
        key = np.append(sc.plane_key, np.uint64(0))
        self._salt = texture.plane_salts(key, texture_seed)  # (F + 2,)
        self._shift = texture.plane_shifts(self._salt)
        self._ground = sc.ground_z_m
        self._bands = [
            (s, min(s + BAND_RAYS, rays.shape[0])) for s in range(0, rays.shape[0], BAND_RAYS)
        ]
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
        d32 = np.ascontiguousarray(d.T, dtype=np.float32)
        sky = shade.sky(d[2], self._ray_len)
        P = d.shape[1]
        grey = np.empty((2, P))
        depth = np.empty((2, P))
        jobs = [(cam, s, e) for cam in range(2) for s, e in self._bands]

        def run(job: tuple[int, int, int]) -> None:
            cam, s, e = job
            g, t = self._band(d[:, s:e], d32[s:e], centres[cam], self._ray_len[s:e])
            grey[cam, s:e] = np.where(np.isfinite(t), g, sky[s:e])
            depth[cam, s:e] = np.where(np.isfinite(t), t, 0.0)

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

    def _band(
        self, d: NDArray, d32: NDArray, centre: NDArray, length: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Grey (Q,) and ray parameter (Q,) (inf = no hit) of rays ``d`` (3, Q) from ``centre``."""
        Q = d.shape[1]
        face = self.caster.mesh_faces(np.broadcast_to(centre, (Q, 3)), d32)
        f = np.where(face >= 0, face, self.F + 1)
        dx, dy, dz = d
        n, a, b = self._n, self._a, self._b
        nd = n[0][f] * dx + n[1][f] * dy + n[2][f] * dz
        num = self._offset[f] - (n.T @ centre)[f]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / nd
        t = np.where((face >= 0) & (t > 0) & np.isfinite(t), t, np.inf)
        if self._ground is not None:  # the analytic ground (face F) where it is nearer
            with np.errstate(divide="ignore", invalid="ignore"):
                tg = (self._ground - centre[2]) / dz
            g = (tg > 0) & (tg < t) & (tg * length <= MAX_RANGE_M)
            t = np.where(g, tg, t)
            f = np.where(g, self.F, f)
            nd = np.where(g, dz, nd)
        hit = np.isfinite(t)
        th = np.where(hit, t, 0.0)
        ad = a[0][f] * dx + a[1][f] * dy + a[2][f] * dz
        bd = b[0][f] * dx + b[1][f] * dy + b[2][f] * dz
        u_m = (a.T @ centre)[f] + th * ad
        v_m = (b.T @ centre)[f] + th * bd
        # footprint: pixel size at the hit, stretched by 1 / |cos incidence| (capped)
        cos = np.abs(nd).astype(np.float32) / length
        np.maximum(cos, np.float32(MIN_COS_INCIDENCE), out=cos)
        footprint = (th * length).astype(np.float32) / (np.float32(self.fx) * cos)
        n_sun = self._n_sun[f]
        cos_sun = np.where(nd > 0, -n_sun, n_sun)  # the side the ray sees (two-sided faces)
        alb = texture.albedo(u_m, v_m, self._salt[f], self._shift[f], footprint)
        return shade.lambert(alb, cos_sun), t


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
