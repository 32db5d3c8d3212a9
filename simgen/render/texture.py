"""Procedural surface texture: hashed grey tiles at several scales in each plane's own 2-D frame.

The albedo of a surface point is a function of the point alone (its plane and its 2-D
coordinates in that plane), so every view of the same point sees the same grey: trackable,
view-consistent structure. Each octave is a grid of square cells of one size whose greys are
drawn by an integer hash of (cell, octave, plane, texture seed); tile junctions give corners at
every scale. Anti-aliasing, twice over: each octave's tiles are averaged over a square the
size of the hit's pixel footprint (a box filter: a tile edge inside a pixel gives that pixel
the covered mix of both greys, so edges move smoothly by fractions of a pixel), and an octave
whose cells would span fewer than ``FADE_HI_PX`` pixels is faded towards its mean grey (gone
below ``FADE_LO_PX``), so far or grazing surfaces turn smooth instead of flickering.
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
    """(F,) per-plane hash salts of plane keys (F,) under ``seed``."""
    seed32 = wrap32(np.array([seed & 0xFFFFFFFF, (seed >> 32) & 0xFFFFFFFF]))
    lo = wrap32(plane_key & np.uint64(0xFFFFFFFF))
    hi = wrap32(plane_key >> np.uint64(32))
    return hash32(lo ^ hash32(hi ^ hash32(seed32[0:1] ^ hash32(seed32[1:2] + _U32(1)))))


def octave_salts(salt: NDArray[np.uint32]) -> list[NDArray[np.uint32]]:
    """Per-octave salts (P,) of plane salts (P,): one xor each."""
    return [salt ^ _U32((0x9E3779B9 * (o + 1)) & 0xFFFFFFFF) for o in range(len(CELL_M))]


def plane_shifts(salt: NDArray[np.uint32]) -> NDArray[np.float32]:
    """(F,) grid offsets in [0, 1) (in cells) per plane, so grids of different planes do not line
    up; octave ``o`` is offset by this fraction of its cell along ``a`` and ``-b``, so the grids
    of one plane do not share edges either (the cell sizes are not multiples of the offsets)."""
    return (hash32(salt ^ _U32(0x5BD1E995)) * (1.0 / 2**32)).astype(np.float32)


def octave_weight(cell_m: float, footprint_m: NDArray) -> NDArray[np.float32]:
    """(P,) weight in [0, 1] of an octave of ``cell_m`` cells at pixel footprints (P,) in metres:
    0 below ``FADE_LO_PX`` pixels per cell, 1 above ``FADE_HI_PX``, linear in between."""
    return _weight(cell_m, 1.0 / np.maximum(np.asarray(footprint_m, dtype=np.float32), np.float32(1e-12)))


def _weight(cell_m: float, inv_footprint: NDArray[np.float32]) -> NDArray[np.float32]:
    scale = np.float32(cell_m / (FADE_HI_PX - FADE_LO_PX))
    w = inv_footprint * scale
    w -= np.float32(FADE_LO_PX / (FADE_HI_PX - FADE_LO_PX))
    np.maximum(w, np.float32(0.0), out=w)
    return np.minimum(w, np.float32(1.0), out=w)


def _value(h: NDArray[np.uint32]) -> NDArray[np.float32]:
    """Uniform values in [0, 1) of combined cell keys (P,) (scrambled in place)."""
    return hash32(h).astype(np.float32) * np.float32(1.0 / 2**32)


def _edge_split(x: NDArray[np.float32], inv_box: NDArray[np.float32]) -> tuple[NDArray, NDArray, NDArray]:
    """The two cells (uint32) on either side of the cell edge nearest to ``x`` (in cells) and the
    share in [0, 1] of the second one in a box of width ``1 / inv_box`` cells centred at ``x``
    (the box reaches no other edge while it is narrower than half a cell)."""
    r = np.floor(x + np.float32(0.5))
    share = x - r
    share *= inv_box
    share += np.float32(0.5)
    np.clip(share, np.float32(0.0), np.float32(1.0), out=share)
    right = r.astype(np.int32).view(np.uint32)
    return right - _U32(1), right, share


def albedo(
    a_m: NDArray, b_m: NDArray, salt: NDArray[np.uint32], shift: NDArray, footprint_m: NDArray
) -> NDArray[np.float32]:
    """Albedo in ``ALBEDO_RANGE`` of surface points, each octave's tiles averaged over a square
    of the pixel's footprint (box-filtered, so tile edges fall between pixels with partial
    coverage instead of snapping to the nearest pixel).

    Parameters
    ----------
    a_m, b_m : (P,) coordinates of the points in their plane's 2-D frame (m)
    salt : (P,) :func:`plane_salts` of each point's plane
    shift : (P,) :func:`plane_shifts` of each point's plane
    footprint_m : (P,) size of one pixel on the surface at that point (m)

    Returns
    -------
    (P,) float32 albedo; a faded octave tends to its mean 0.5
    """
    fp = np.maximum(np.asarray(footprint_m, dtype=np.float32), np.float32(1e-12))
    inv_fp = 1.0 / fp
    lo, hi = ALBEDO_RANGE
    total = np.full(np.shape(a_m), np.float32(lo + (hi - lo) * 0.5))  # every octave at its mean
    for o, (cell, w, s) in enumerate(zip(CELL_M, WEIGHT, octave_salts(salt))):
        weight = _weight(cell, inv_fp)
        if not np.any(weight):
            continue
        inv = np.float32(1.0 / cell)
        off = shift * np.float32((o + 1) / len(CELL_M))  # in cells; float32: coordinates near the origin
        inv_box = inv_fp * np.float32(cell)  # 1 / box width in cells
        a0, a1, sa = _edge_split(a_m * inv + off, inv_box)
        b0, b1, sb = _edge_split(b_m * inv - off, inv_box)
        a0 *= _U32(0x9E3779B1)
        a1 *= _U32(0x9E3779B1)
        b0 *= _U32(0x85EBCA77)
        b1 *= _U32(0x85EBCA77)
        b0 ^= s
        b1 ^= s
        v = _value(a0 ^ b0)  # bilinear in the two shares: the box average of four cells
        v += sa * (_value(a1 ^ b0) - v)
        row1 = _value(a0 ^ b1)  # the cells across the nearest edge in b
        row1 += sa * (_value(a1 ^ b1) - row1)
        v += sb * (row1 - v)
        v -= np.float32(0.5)
        v *= weight
        v *= np.float32((hi - lo) * w)
        total += v
    return total
