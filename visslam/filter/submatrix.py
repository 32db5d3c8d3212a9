"""Copy the rows and columns ``idx`` of a covariance, ``P[np.ix_(idx, idx)]``, by contiguous runs.

Marginalizing landmarks keeps the sorted columns of the others: a few long runs, since only the
few landmarks whose tracks ended are dropped. Copying those runs as slices (rows first, then
columns) moves the same numbers as fancy indexing in about a third of its time on the filter's
matrices (a few hundred columns); with many short runs fancy indexing is used.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

MAX_RUNS = 32  # beyond, a slice copy per run costs more than one fancy-indexing pass


def runs(idx: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Where the increasing ``idx`` (k,) breaks into runs of consecutive values: the positions
    in ``idx`` at which each run starts (r,) and stops (r,)."""
    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    return np.concatenate([[0], breaks]), np.concatenate([breaks, [idx.shape[0]]])


def take_rows_cols(P: NDArray[np.float64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
    """``P[np.ix_(idx, idx)]`` (k, k), a new array, for strictly increasing indices ``idx`` (k,)
    into the square ``P`` (n, n)."""
    idx = np.asarray(idx, dtype=np.int64)
    k = idx.shape[0]
    if k == 0:
        return np.empty((0, 0), dtype=P.dtype)
    start, stop = runs(idx)
    if start.shape[0] > MAX_RUNS:
        return P[np.ix_(idx, idx)]
    pairs = [(slice(int(idx[a]), int(idx[b - 1]) + 1), slice(int(a), int(b))) for a, b in zip(start, stop)]
    rows = np.empty((k, P.shape[1]), dtype=P.dtype)
    for src, dst in pairs:
        rows[dst] = P[src]
    out = np.empty((k, k), dtype=P.dtype)
    for src, dst in pairs:
        out[:, dst] = rows[:, src]
    return out
