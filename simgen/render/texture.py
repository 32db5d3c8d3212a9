"""Procedural surface texture: hashed grey tiles at several scales in each plane's own 2-D frame.

The albedo of a surface point is a function of the point alone (its plane and its 2-D
coordinates in that plane), so every view of the same point sees the same grey: trackable,
view-consistent structure. Each octave is a grid of square cells of one size whose greys are
drawn by an integer hash of (cell, octave, plane, texture seed); tile junctions give corners at
every scale. An octave whose cells would span fewer than ``FADE_HI_PX`` pixels at the hit's
footprint is faded towards its mean grey (gone below ``FADE_LO_PX``), so far or grazing
surfaces turn smooth instead of flickering from frame to frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

# cell sizes (m) and weights of the octaves, fine to coarse; the weights sum to 1
CELL_M = (0.2, 0.8, 3.2)
WEIGHT = (0.34, 0.33, 0.33)
FADE_LO_PX = 2.0
FADE_HI_PX = 4.0
ALBEDO_RANGE = (0.12, 0.95)

_U32 = np.uint32


def hash32(x: NDArray[np.uint32]) -> NDArray[np.uint32]:
    """A 32-bit integer scramble of (P,) uint32 (lowbias32: xorshift-multiply rounds), in place."""
    x ^= x >> _U32(16)
    x *= _U32(0x7FEB352D)
    x ^= x >> _U32(15)
    x *= _U32(0x846CA68B)
    x ^= x >> _U32(16)
    return x


def wrap32(values: NDArray) -> NDArray[np.uint32]:
    """Integers (P,) reduced modulo 2**32 to uint32."""
    return np.asarray(values).astype(np.int64).astype(np.uint32)


def plane_salts(plane_key: NDArray[np.uint64], seed: int) -> NDArray[np.uint32]:
    """(n_octaves, F) per-plane, per-octave hash salts of plane keys (F,) under ``seed``."""
    seed32 = wrap32(np.array([seed & 0xFFFFFFFF, (seed >> 32) & 0xFFFFFFFF]))
    lo = wrap32(plane_key & np.uint64(0xFFFFFFFF))
    hi = wrap32(plane_key >> np.uint64(32))
    out = []
    for o in range(len(CELL_M)):
        octave = hash32(seed32[1:2] + _U32((o * 0x9E3779B9 + 1) & 0xFFFFFFFF))
        out.append(hash32(lo ^ hash32(hi ^ hash32(seed32[0:1] ^ octave))))
    return np.stack(out)


def unit_float(h: NDArray[np.uint32]) -> NDArray[np.float64]:
    """uint32 hashes (P,) -> uniform values in [0, 1)."""
    return h * (1.0 / 2**32)


def plane_shifts(salts: NDArray[np.uint32]) -> NDArray[np.float64]:
    """(n_octaves, F) grid offsets in metres, one per plane and octave, so octave grids of one
    plane, and grids of different planes, do not line up."""
    return np.stack([unit_float(hash32(salts[o] ^ _U32(0x5BD1E995))) * c for o, c in enumerate(CELL_M)])


def octave_weight(cell_m: float, footprint_m: NDArray) -> NDArray[np.float64]:
    """(P,) weight in [0, 1] of an octave of ``cell_m`` cells at pixel footprints (P,) in metres:
    0 below ``FADE_LO_PX`` pixels per cell, 1 above ``FADE_HI_PX``, linear in between."""
    px_per_cell = cell_m / np.maximum(footprint_m, 1e-12)
    return np.clip((px_per_cell - FADE_LO_PX) * (1.0 / (FADE_HI_PX - FADE_LO_PX)), 0.0, 1.0)


def cell_value(i: NDArray[np.uint32], j: NDArray[np.uint32], salt: NDArray[np.uint32]) -> NDArray[np.float64]:
    """(P,) uniform values in [0, 1) of cells ``(i, j)`` (P,) (uint32, wrapped) of salts (P,)."""
    h = i * _U32(0x9E3779B1)
    h ^= j * _U32(0x85EBCA77)
    h ^= salt
    return unit_float(hash32(h))


def albedo(
    a_m: NDArray, b_m: NDArray, salt: NDArray[np.uint32], shift_m: NDArray, footprint_m: NDArray
) -> NDArray[np.float64]:
    """Albedo in ``ALBEDO_RANGE`` of surface points.

    Parameters
    ----------
    a_m, b_m : (P,) coordinates of the points in their plane's 2-D frame (m)
    salt : (n_octaves, P) :func:`plane_salts` of each point's plane
    shift_m : (n_octaves, P) :func:`plane_shifts` of each point's plane
    footprint_m : (P,) size of one pixel on the surface at that point (m)

    Returns
    -------
    (P,) albedo; a faded octave tends to its mean 0.5
    """
    total = np.zeros(np.shape(a_m))
    for o, (cell, w) in enumerate(zip(CELL_M, WEIGHT)):
        weight = octave_weight(cell, footprint_m)
        if not np.any(weight > 0):
            total += 0.5 * w
            continue
        inv = 1.0 / cell
        i = np.floor((a_m + shift_m[o]) * inv).astype(np.int64).astype(np.uint32)
        j = np.floor((b_m - shift_m[o]) * inv).astype(np.int64).astype(np.uint32)
        total += w * (0.5 + weight * (cell_value(i, j, salt[o]) - 0.5))
    lo, hi = ALBEDO_RANGE
    return lo + (hi - lo) * total
