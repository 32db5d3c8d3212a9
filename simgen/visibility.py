"""Which landmarks each frame sees: depth, range, both images, disparity, occlusion.

All candidate (frame, landmark) pairs within range come from one KD-tree query per block
of frames and are projected at once; occlusion rays of the surviving pairs are cast in one
batched call per block (embree when ``embreex`` imports, trimesh's exact triangle
intersector otherwise). Blocks are bounded in frames and in candidate pairs, so memory
stays flat in N and in the landmark density.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from visslam.core import se3
from visslam.core.stereo import StereoCamera

_FRAMES_PER_BLOCK = 256
# Candidate pairs per block: bounds the working memory (about 0.3 kB per candidate at peak)
MAX_CANDIDATES_PER_BLOCK = 1_000_000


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
    max_candidates: int = MAX_CANDIDATES_PER_BLOCK,
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """All visible (frame, landmark) pairs, sorted by frame then landmark.

    The concatenation of :func:`visible_blocks` (same parameters); see there.

    Returns
    -------
    frame : (P,) int64
    landmark : (P,) int64
    z_px : (P, 4) true observations ``[uL, vL, uR, vR]``
    """
    blocks = list(
        visible_blocks(
            camera, world_T_imu, m_world, width=width, height=height, min_depth=min_depth,
            max_range=max_range, min_disparity=min_disparity, mesh=mesh, use_embree=use_embree,
            progress=progress, max_candidates=max_candidates,
        )
    )
    return (
        np.concatenate([b[2] for b in blocks]),
        np.concatenate([b[3] for b in blocks]),
        np.concatenate([b[4] for b in blocks]).reshape(-1, 4),
    )


def frame_blocks(counts: NDArray[np.int64], max_frames: int, max_candidates: int) -> list[tuple[int, int]]:
    """Consecutive ``[k0, k1)`` ranges covering all frames, each at most ``max_frames`` long
    and, unless one frame alone exceeds it, with at most ``max_candidates`` candidate pairs
    (``counts`` (N,) per frame): the first ``max_frames`` frames of each block count, then
    the block is cut where the running sum would pass the budget."""
    N = counts.shape[0]
    out, k0 = [], 0
    while k0 < N:
        run = np.cumsum(counts[k0 : k0 + max_frames])
        k1 = k0 + max(1, int(np.searchsorted(run, max_candidates, side="right")))
        out.append((k0, k1))
        k0 = k1
    return out


def visible_blocks(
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
    max_candidates: int = MAX_CANDIDATES_PER_BLOCK,
    check_total: Callable[[int], None] | None = None,
) -> Iterator[tuple[int, int, NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]]:
    """The visible pairs block of frames by block, so memory is bounded by one block.

    Frames are taken in consecutive blocks of at most 256 frames and about
    ``max_candidates`` candidate pairs (landmarks within range, counted first by a KD-tree
    query), so the working memory does not grow with N or with the landmark density; the
    pairs do not depend on where the blocks are cut. Occlusion rays are cast per block
    with one intersector.

    Parameters
    ----------
    camera : the stereo rig
    world_T_imu : (N, 4, 4) poses
    m_world : (L, 3) landmarks
    max_range : distance from the left camera within which a landmark is visible, one for
        all or (L,) one per landmark
    mesh : occluder, or None for no occlusion
    use_embree : None = embree if available, True = require it, False = triangle intersector
    progress : called with the fraction of frames done so far
    max_candidates : candidate pairs per block (a single frame may exceed it)
    check_total : called with the total number of candidate pairs before any is projected
        (it may raise to refuse the work)

    Yields
    ------
    k0, k1 : the block's frames ``k0 <= k < k1``; every frame is in exactly one block
    frame, landmark : (P,) int64 the block's visible pairs, sorted by frame then landmark
    z_px : (P, 4) true observations ``[uL, vL, uR, vR]``
    """
    N = world_T_imu.shape[0]
    cam_T_world = camera.cam_T_imu @ se3.inverse(world_T_imu)  # (N, 4, 4)
    centres = (world_T_imu @ camera.imu_T_cam)[:, :3, 3]
    M = camera.M
    range_m = np.broadcast_to(np.asarray(max_range, dtype=np.float64), m_world.shape[:1])
    per_landmark = m_world.shape[0] > 0 and range_m.min() < range_m.max()
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 4)))
    if m_world.shape[0] == 0:
        yield (0, N, *empty)
        return
    tree = cKDTree(m_world)
    radius = float(range_m.max())
    counts = np.asarray(tree.query_ball_point(centres, r=radius, return_length=True), dtype=np.int64)
    if check_total is not None:
        check_total(int(counts.sum()))
    intersector = make_intersector(mesh, use_embree) if mesh is not None else None
    for k0, k1 in frame_blocks(counts, _FRAMES_PER_BLOCK, max_candidates):
        if counts[k0:k1].sum() == 0:
            yield (k0, k1, *empty)
            continue
        # sorted lists, so the pairs come out sorted by frame, then landmark
        near = tree.query_ball_point(centres[k0:k1], r=radius, return_sorted=True)
        f = np.repeat(np.arange(k0, k1), counts[k0:k1])
        j = np.fromiter(itertools.chain.from_iterable(near), dtype=np.int64, count=f.shape[0])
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
        f, j, z = f[ok], j[ok], z[ok]
        if intersector is not None and f.size:
            hidden = occluded_with(intersector, centres[f], m_world[j])
            f, j, z = f[~hidden], j[~hidden], z[~hidden]
        yield k0, k1, f, j, z
        if progress is not None:
            progress(k1 / N)


def occluded(
    mesh: trimesh.Trimesh, origins: NDArray, targets: NDArray, use_embree: bool | None = None
) -> NDArray[np.bool_]:
    """(P,) True where the segment from ``origins`` (P, 3) to ``targets`` (P, 3) crosses the mesh
    before reaching the target; a hit within 2 cm + 0.1 % of the distance counts as the target
    itself (points sampled on the mesh surface, float32 in embree)."""
    return occluded_with(make_intersector(mesh, use_embree), origins, targets)


def occluded_with(intersector: object, origins: NDArray, targets: NDArray) -> NDArray[np.bool_]:
    """:func:`occluded` with a ready intersector (built once, reused for every block)."""
    d = targets - origins
    dist = np.linalg.norm(d, axis=1)
    unit = d / np.maximum(dist, 1e-12)[:, None]
    locations, index_ray, _ = intersector.intersects_location(origins, unit, multiple_hits=False)
    hidden = np.zeros(origins.shape[0], dtype=bool)
    if len(index_ray):
        hit = np.linalg.norm(locations - origins[index_ray], axis=1)
        hidden[index_ray] = hit < dist[index_ray] - (0.02 + 1e-3 * dist[index_ray])
    return hidden
