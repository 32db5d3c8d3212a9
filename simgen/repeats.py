"""Repeated frames, the course files' quirk: frame k+1's features repeat frame k's pixels exactly.

Measured with :mod:`visslam.diagnostics.repeats` on the real files: 91 of 1105 frame pairs of
0027.npz (8.2 %), 153 of 1009 of 03.npz (15.2 %), always isolated (never two pairs in a row: the
gap between repeated pairs is at least 2 frames) and otherwise irregular (gaps with mean 11.8 and
std 10.1 frames on 0027.npz, 6.5 and 6.3 on 03.npz, close to geometric). Modelled as a two-state
chain over the pairs: after a repeated pair the next is never repeated, otherwise it is with
probability ``q = f / (1 - f)``, so the long-run share of repeated pairs is ``f`` and the gaps
are ``1 + Geometric(q)`` (mean ``1 / f``, std ``sqrt(1 - q) / q``: 10.6 for ``f = 0.082``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def repeated_pairs(n_frames: int, fraction: float, rng: np.random.Generator) -> NDArray[np.int64]:
    """(R,) frames k+1 in [1, N-1] that repeat frame k, never two consecutive.

    The chain above, vectorised: pair k is a candidate with probability ``q``; within each run
    of consecutive candidates the chain takes the first, third, fifth, ... (a taken pair forbids
    the next, a forbidden one frees the one after). Draws ``rng.random(N - 1)``."""
    if n_frames < 2 or fraction <= 0:
        return np.zeros(0, dtype=np.int64)
    q = fraction / (1.0 - fraction)
    candidate = rng.random(n_frames - 1) < q
    k = np.flatnonzero(candidate)
    if k.size == 0:
        return k.astype(np.int64)
    run_start = np.concatenate([[True], np.diff(k) != 1])
    start = np.maximum.accumulate(np.where(run_start, k, 0))
    return (k[(k - start) % 2 == 0] + 1).astype(np.int64)


def repeat_frames(frame: NDArray, column: NDArray, z: NDArray, outlier: NDArray,
                  repeated: NDArray) -> tuple[NDArray, NDArray, NDArray[np.int64]]:
    """Give every column seen in frames r-1 and r, for each r of ``repeated``, its pixels of r-1.

    Parameters
    ----------
    frame, column : (P,) observations sorted by frame then column
    z : (P, 4) pixels; outlier : (P,) mismatch flags (a repeated mismatch stays one)
    repeated : (R,) ascending frames r

    Returns
    -------
    z, outlier : new arrays (P, 4) and (P,)
    done : (R',) the frames of ``repeated`` that share at least one column with their predecessor
    """
    z, outlier = z.copy(), outlier.copy()
    done = []
    for r in repeated:
        s, e = np.searchsorted(frame, [r, r + 1])
        ps, pe = np.searchsorted(frame, [r - 1, r])
        prev, cur = column[ps:pe], column[s:e]
        if prev.size == 0 or cur.size == 0:
            continue
        idx = np.minimum(np.searchsorted(prev, cur), prev.size - 1)
        shared = prev[idx] == cur
        if not np.any(shared):
            continue
        rows = s + np.flatnonzero(shared)
        z[rows] = z[ps + idx[shared]]
        outlier[rows] = outlier[ps + idx[shared]]
        done.append(r)
    return z, outlier, np.array(done, dtype=np.int64)
