"""First hits of camera rays on a :class:`~simgen.render.scene.RenderScene`.

Triangles are cast with embree (``embreex``, the engine behind trimesh's
``ray_pyembree``; called directly because trimesh's wrapper copies and normalizes every ray
again, which costs more than the cast) or, without ``embreex``, with trimesh's exact
triangle intersector (much slower; said once on stderr). Embree only names the triangle; the
renderer recomputes the distance in float64 from that triangle's plane (and intersects the
analytic ground exactly), so depth is exact up to rounding.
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
        self._trimesh = None
        if scene.mesh is None:
            return
        if use_embree is not False and embree_available():
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh

            v = np.asarray(scene.mesh.vertices, dtype=np.float64)
            self._centre = 0.5 * (v.min(axis=0) + v.max(axis=0))  # float32 precision near the scene
            self._embree = rtcore_scene.EmbreeScene()
            TriangleMesh(
                scene=self._embree,
                vertices=(v - self._centre).astype(np.float32),
                indices=np.asarray(scene.mesh.faces, dtype=np.int32),
            )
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

    def mesh_faces(self, origins: NDArray, directions: NDArray) -> NDArray[np.int64]:
        """(P,) index of the first triangle each ray (P, 3), (P, 3) hits, -1 for none."""
        if self._embree is not None:
            o = (origins - self._centre).astype(np.float32)
            d = directions.astype(np.float32)
            return np.asarray(self._embree.run(o, d), dtype=np.int64)
        if self._trimesh is not None:
            return np.asarray(self._trimesh.intersects_first(origins, directions), dtype=np.int64)
        return np.full(origins.shape[0], -1, dtype=np.int64)
