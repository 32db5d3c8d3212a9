"""Which landmarks each frame sees: depth, range, both images, disparity, occlusion.

All candidate (frame, landmark) pairs within range come from one KD-tree query per block
of frames and are projected at once; occlusion rays for every surviving pair are cast in
one batched call (embree when ``embreex`` imports, trimesh's exact triangle intersector
otherwise).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from visslam.core import se3
from visslam.core.stereo import StereoCamera

_FRAMES_PER_BLOCK = 256


def make_intersector(mesh: trimesh.Trimesh, use_embree: bool | None = None) -> object:
    """A trimesh ray intersector: embree if available (or requested), else the triangle one."""
    if use_embree is not False:
        try:
            from trimesh.ray import ray_pyembree  # imports embreex; fails without it

            return ray_pyembree.RayMeshIntersector(mesh)
        except ImportError:
            if use_embree:
                raise
    from trimesh.ray import ray_triangle

    return ray_triangle.RayMeshIntersector(mesh)


def in_view(
    camera: StereoCamera,
    z: NDArray,
    depth: NDArray,
    width: int,
    height: int,
    min_depth: float,
    min_disparity: float,
) -> NDArray[np.bool_]:
    """(P,) True where observation ``z`` (P, 4) of a point at optical depth (P,) is visible:
    beyond ``min_depth``, inside both images (``0 <= u < width``, ``0 <= v < height``) and
    with disparity ``uL - uR >= min_disparity``."""
    u_ok = (z[:, 0] >= 0) & (z[:, 0] < width) & (z[:, 2] >= 0) & (z[:, 2] < width)
    v_ok = (z[:, 1] >= 0) & (z[:, 1] < height) & (z[:, 3] >= 0) & (z[:, 3] < height)
    return (depth > min_depth) & u_ok & v_ok & (z[:, 0] - z[:, 2] >= min_disparity)


def visible_pairs(
    camera: StereoCamera,
    world_T_imu: NDArray,
    m_world: NDArray,
    *,
    width: int,
    height: int,
    min_depth: float,
    max_range: float | NDArray,
    min_disparity: float,
    mesh: trimesh.Trimesh | None = None,
    use_embree: bool | None = None,
    progress: Callable[[float], None] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """All visible (frame, landmark) pairs, sorted by frame then landmark.

    Parameters
    ----------
    camera : the stereo rig
    world_T_imu : (N, 4, 4) poses
    m_world : (L, 3) landmarks
    max_range : distance from the left camera within which a landmark is visible, one for
        all or (L,) one per landmark
    mesh : occluder, or None for no occlusion
    use_embree : None = embree if available, True = require it, False = triangle intersector
    progress : called with the fraction of frames projected so far

    Returns
    -------
    frame : (P,) int64
    landmark : (P,) int64
    z_px : (P, 4) true observations ``[uL, vL, uR, vR]``
    """
    cam_T_world = camera.cam_T_imu @ se3.inverse(world_T_imu)  # (N, 4, 4)
    centres = (world_T_imu @ camera.imu_T_cam)[:, :3, 3]
    M = camera.M
    range_m = np.broadcast_to(np.asarray(max_range, dtype=np.float64), m_world.shape[:1])
    per_landmark = m_world.shape[0] > 0 and range_m.min() < range_m.max()
    frames, lms, zs = [], [], []
    if m_world.shape[0] > 0:
        tree = cKDTree(m_world)
        for k0 in range(0, world_T_imu.shape[0], _FRAMES_PER_BLOCK):
            k1 = min(k0 + _FRAMES_PER_BLOCK, world_T_imu.shape[0])
            near = tree.query_ball_point(centres[k0:k1], r=float(range_m.max()))
            counts = np.fromiter((len(n) for n in near), dtype=np.int64, count=k1 - k0)
            if counts.sum() == 0:
                continue
            f = np.repeat(np.arange(k0, k1), counts)
            j = np.concatenate([np.asarray(n, dtype=np.int64) for n in near])
            order = np.lexsort((j, f))
            f, j = f[order], j[order]
            if per_landmark:  # the query used the largest range: apply each landmark's own
                within = np.linalg.norm(m_world[j] - centres[f], axis=1) <= range_m[j]
                f, j = f[within], j[within]
            q = np.einsum("pij,pj->pi", cam_T_world[f, :3, :3], m_world[j]) + cam_T_world[f, :3, 3]
            depth = q[:, 2]
            front = depth > min_depth
            f, j, q, depth = f[front], j[front], q[front], depth[front]
            qh = np.concatenate([q, np.ones((q.shape[0], 1))], axis=1)
            z = (qh / depth[:, None]) @ M.T  # z = M pi(q)
            ok = in_view(camera, z, depth, width, height, min_depth, min_disparity)
            frames.append(f[ok])
            lms.append(j[ok])
            zs.append(z[ok])
            if progress is not None:
                progress(k1 / world_T_imu.shape[0])
    if not frames:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4))
    frame, landmark, z_px = np.concatenate(frames), np.concatenate(lms), np.concatenate(zs)
    if mesh is not None and len(frame):
        hidden = occluded(mesh, centres[frame], m_world[landmark], use_embree)
        frame, landmark, z_px = frame[~hidden], landmark[~hidden], z_px[~hidden]
    return frame, landmark, z_px


def occluded(
    mesh: trimesh.Trimesh, origins: NDArray, targets: NDArray, use_embree: bool | None = None
) -> NDArray[np.bool_]:
    """(P,) True where the segment from ``origins`` (P, 3) to ``targets`` (P, 3) crosses the mesh
    before reaching the target; a hit within 2 cm + 0.1 % of the distance counts as the target
    itself (points sampled on the mesh surface, float32 in embree)."""
    d = targets - origins
    dist = np.linalg.norm(d, axis=1)
    unit = d / np.maximum(dist, 1e-12)[:, None]
    intersector = make_intersector(mesh, use_embree)
    locations, index_ray, _ = intersector.intersects_location(origins, unit, multiple_hits=False)
    hidden = np.zeros(origins.shape[0], dtype=bool)
    if len(index_ray):
        hit = np.linalg.norm(locations - origins[index_ray], axis=1)
        hidden[index_ray] = hit < dist[index_ray] - (0.02 + 1e-3 * dist[index_ray])
    return hidden
