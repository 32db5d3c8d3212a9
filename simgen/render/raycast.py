"""First hits of camera rays on a :class:`~simgen.render.scene.RenderScene`.

Triangles are cast with embree (``embreex``, the engine behind trimesh's
``ray_pyembree``; called directly because trimesh's wrapper copies and normalizes every ray
again, which costs more than the cast) or, without ``embreex``, with trimesh's exact
triangle intersector (much slower; said once on stderr). Embree only names the triangle; the
renderer recomputes the distance in float64 from that triangle's plane (and intersects the
analytic ground exactly), so depth is exact up to rounding.

Embree's fast (non-robust) mode is about 1.8x faster than its watertight robust mode but lets
about one ray in three million slip through a shared edge; :func:`isolated_pixels` finds such
pixels (whose plane differs from all four neighbours') and the renderer casts just those again
in robust mode.
"""

from __future__ import annotations

import sys

import numpy as np
from numpy.typing import NDArray

from simgen.render.scene import RenderScene

MAX_RANGE_M = 10_000.0  # ground beyond this is sky (depth 0)
_warned = False


def embree_available() -> bool:
    """True when ``embreex`` imports."""
    try:
        import embreex.rtcore_scene  # noqa: F401
    except ImportError:
        return False
    return True


class Raycaster:
    """Casts rays against one scene.

    Parameters
    ----------
    scene : the scene
    use_embree : None = embree when available (else the triangle intersector, with one note on
        stderr), True = require embree, False = never
    """

    def __init__(self, scene: RenderScene, use_embree: bool | None = None) -> None:
        self.scene = scene
        self.engine = "none"
        self._embree = None
        self._robust = None
        self._trimesh = None
        if scene.mesh is None:
            return
        if use_embree is not False and embree_available():
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            # float32 vertices relative to the origin, where float32 is precise
            v = (np.asarray(scene.mesh.vertices) - scene.origin_m).astype(np.float32)
            faces = np.asarray(scene.mesh.faces, dtype=np.int32)
            self._embree = rtcore_scene.EmbreeScene(robust=False)
            self._robust = rtcore_scene.EmbreeScene(robust=True)  # watertight: for the re-casts
            for target in (self._embree, self._robust):
                TriangleMesh(scene=target, vertices=v, indices=faces)
            self.engine = "embree"
            return
        if use_embree:
            raise ImportError("embreex is not installed (pip install embreex)")
        from trimesh.ray import ray_triangle

        global _warned
        if not _warned:
            print(
                "simgen: embreex not available: ray casting with trimesh's triangle intersector "
                "(much slower; pip install embreex)",
                file=sys.stderr,
            )
            _warned = True
        self._trimesh = ray_triangle.RayMeshIntersector(scene.mesh)
        self.engine = "trimesh"

    @property
    def watertight(self) -> bool:
        """False when :meth:`mesh_faces` may let rays slip through shared edges (fast embree)."""
        return self._embree is None

    def mesh_faces(self, origins: NDArray, directions: NDArray, robust: bool = False) -> NDArray[np.intp]:
        """(P,) index of the first triangle each ray (P, 3), (P, 3) hits, -1 for none;
        ``robust`` casts with embree's watertight mode."""
        if self._embree is not None:
            o = np.empty(np.shape(origins), dtype=np.float32)
            np.subtract(origins, self.scene.origin_m, out=o, casting="same_kind")
            d = np.ascontiguousarray(directions, dtype=np.float32)
            return np.asarray((self._robust if robust else self._embree).run(o, d), dtype=np.intp)
        if self._trimesh is not None:
            return np.asarray(self._trimesh.intersects_first(origins, directions), dtype=np.intp)
        return np.full(origins.shape[0], -1, dtype=np.intp)


def isolated_pixels(plane_id: NDArray) -> NDArray[np.intp]:
    """Flat indices of interior pixels of a (H, W) image of plane ids whose id differs from
    all four neighbours' (a ray that slipped through an edge, or a sub-pixel sliver)."""
    c = plane_id[1:-1, 1:-1]
    iso = (c != plane_id[:-2, 1:-1]) & (c != plane_id[2:, 1:-1])
    iso &= (c != plane_id[1:-1, :-2]) & (c != plane_id[1:-1, 2:])
    r, k = np.nonzero(iso)
    return (r + 1) * plane_id.shape[1] + (k + 1)
