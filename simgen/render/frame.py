"""One rectified stereo pair and the left depth image, in memory.

Pixel ``(u, v)`` (column, row) is sampled at its centre ``u = column``, ``v = row``, on the ray
``K^-1 [u, v, 1]`` of the left optical frame; the right camera sits at ``+baseline`` along the
left camera's x axis with the same rotation, so both cameras share one set of ray directions
and are cast in one call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from simgen.render import shade, texture
from simgen.render.raycast import Raycaster

MIN_COS_INCIDENCE = 0.02  # grazing hits: cap the footprint stretch at 1 / this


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


def render_pair(
    caster: Raycaster,
    world_T_cam: NDArray,
    K: NDArray,
    baseline_m: float,
    width: int,
    height: int,
    texture_seed: int,
    rays_cam: NDArray | None = None,
) -> StereoRender:
    """Render the stereo pair seen from the left camera pose ``world_T_cam`` (4, 4).

    Parameters
    ----------
    caster : ray caster of the scene
    world_T_cam : (4, 4) pose of the left optical frame (x right, y down, z forward)
    K : (3, 3) intrinsics of both cameras
    baseline_m : right camera offset along the left x axis
    width, height : image size (px)
    texture_seed : seed of the procedural texture
    rays_cam : (H * W, 3) :func:`pixel_rays` of ``K`` (pass it to reuse it across frames)

    Returns
    -------
    :class:`StereoRender`
    """
    if rays_cam is None:
        rays_cam = pixel_rays(K, width, height)
    P = rays_cam.shape[0]
    R = np.asarray(world_T_cam, dtype=np.float64)[:3, :3]
    c_left = np.asarray(world_T_cam, dtype=np.float64)[:3, 3]
    c_right = c_left + baseline_m * R[:, 0]
    d_world = rays_cam @ R.T  # (P, 3); the z = 1 scaling makes the ray parameter the depth
    directions = np.concatenate([d_world, d_world])
    origins = np.concatenate([np.broadcast_to(c_left, (P, 3)), np.broadcast_to(c_right, (P, 3))])
    face, t = caster.first_hit(origins, directions)
    grey = np.empty(2 * P)
    hit = face >= 0
    miss = ~hit
    grey[miss] = shade.sky(directions[miss])
    if np.any(hit):
        grey[hit] = surface_grey(caster, origins[hit], directions[hit], face[hit], t[hit], K, texture_seed)
    depth = np.where(hit, t, 0.0)
    shape = (height, width)
    return StereoRender(
        left=grey[:P].reshape(shape),
        right=grey[P:].reshape(shape),
        depth_m=depth[:P].reshape(shape),
        right_depth_m=depth[P:].reshape(shape),
    )


def surface_grey(
    caster: Raycaster, origins: NDArray, directions: NDArray, face: NDArray, t: NDArray, K: NDArray, seed: int
) -> NDArray[np.float64]:
    """(Q,) shaded texture grey of hits ``origins + t directions`` (Q, 3) on faces (Q,)."""
    sc = caster.scene
    p = origins + t[:, None] * directions
    n = sc.normal[face]
    length = np.linalg.norm(directions, axis=1)
    cos = np.einsum("qi,qi->q", n, directions) / length
    n_facing = n * np.where(cos > 0, -1.0, 1.0)[:, None]  # two-sided: the side the ray sees
    fx = float(K[0, 0])
    footprint = t * length / (fx * np.maximum(np.abs(cos), MIN_COS_INCIDENCE))
    a = np.einsum("qi,qi->q", p, sc.axis_a[face])
    b = np.einsum("qi,qi->q", p, sc.axis_b[face])
    alb = texture.albedo(a, b, sc.plane_key[face], footprint, seed)
    return shade.lambert(alb, n_facing)
