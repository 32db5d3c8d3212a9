"""Procedural surface texture: hashed grey tiles at several scales in each plane's own 2-D frame.

The albedo of a surface point is a function of the point alone (its plane and its 2-D
coordinates in that plane), so every view of the same point sees the same grey: trackable,
view-consistent structure. Each octave is a grid of square cells of one size whose greys are
drawn by an integer hash of (cell, octave, plane, texture seed); tile junctions give corners at
every scale. An octave whose cells would be smaller than a few pixels at the hit's footprint is
faded to its mean grey, so far or grazing surfaces turn smooth instead of flickering.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# cell sizes (m) and weights of the octaves, fine to coarse; the weights sum to 1
CELL_M = (0.2, 0.8, 3.2)
WEIGHT = (0.34, 0.33, 0.33)
# an octave has full weight when a cell spans >= FADE_HI_PX pixels and none below FADE_LO_PX
FADE_LO_PX = 2.0
FADE_HI_PX = 4.0
ALBEDO_RANGE = (0.12, 0.95)

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_PX = np.uint64(0x9E3779B97F4A7C15)
_PY = np.uint64(0xC2B2AE3D27D4EB4F)


def mix64(x: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """The splitmix64 finalizer: a bijective scramble of (P,) uint64 (wrapping arithmetic)."""
    x = x ^ (x >> np.uint64(30))
    x = x * _M1
    x = x ^ (x >> np.uint64(27))
    x = x * _M2
    return x ^ (x >> np.uint64(31))


def hash_key(*values: int) -> np.uint64:
    """One uint64 key from integers (seed, octave, ...), for salting :func:`cell_value`."""
    h = np.zeros(1, dtype=np.uint64)
    for v in values:
        h = mix64(h ^ np.array([v], dtype=np.int64).view(np.uint64))
    return h[0]


def cell_value(i: NDArray[np.int64], j: NDArray[np.int64], salt: NDArray[np.uint64]) -> NDArray[np.float64]:
    """(P,) uniform values in [0, 1) of the cells ``(i, j)`` (P,) under per-point ``salt`` (P,)."""
    h = mix64(i.view(np.uint64) * _PX ^ j.view(np.uint64) * _PY ^ salt)
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 2**53)


def octave_weight(cell_m: float, footprint_m: NDArray) -> NDArray[np.float64]:
    """(P,) weight in [0, 1] of an octave of ``cell_m`` cells at pixel footprints (P,) in metres:
    0 below ``FADE_LO_PX`` pixels per cell, 1 above ``FADE_HI_PX``, linear in between."""
    px_per_cell = cell_m / np.maximum(footprint_m, 1e-12)
    return np.clip((px_per_cell - FADE_LO_PX) / (FADE_HI_PX - FADE_LO_PX), 0.0, 1.0)


def albedo(
    a_m: NDArray, b_m: NDArray, plane_key: NDArray[np.uint64], footprint_m: NDArray, seed: int
) -> NDArray[np.float64]:
    """Albedo in ``ALBEDO_RANGE`` of surface points.

    Parameters
    ----------
    a_m, b_m : (P,) coordinates of the points in their plane's 2-D frame (m)
    plane_key : (P,) hash of each point's plane (coplanar faces share it)
    footprint_m : (P,) size of one pixel on the surface at that point (m)
    seed : texture seed

    Returns
    -------
    (P,) albedo; faded octaves contribute their mean 0.5
    """
    total = np.full(a_m.shape, 0.0)
    for o, (cell, w) in enumerate(zip(CELL_M, WEIGHT)):
        weight = octave_weight(cell, footprint_m)
        value = np.full(a_m.shape, 0.5)
        live = weight > 0
        if np.any(live):
            salt = plane_key[live] ^ hash_key(seed, o)
            # a per-plane, per-octave offset so octave grids (and planes) do not align
            shift = cell_value(np.zeros(1, np.int64), np.ones(1, np.int64), salt) * cell
            i = np.floor((a_m[live] + shift) / cell).astype(np.int64)
            j = np.floor((b_m[live] - shift) / cell).astype(np.int64)
            v = cell_value(i, j, salt)
            value[live] = 0.5 + weight[live] * (v - 0.5)
        total += w * value
    lo, hi = ALBEDO_RANGE
    return lo + (hi - lo) * total
