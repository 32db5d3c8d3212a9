"""Copy the rows and columns ``idx`` of a covariance, ``P[np.ix_(idx, idx)]``, by contiguous runs.

Marginalizing landmarks keeps the sorted columns of the others: a few long runs, since only the
few landmarks whose tracks ended are dropped. Copying those runs as slices (rows first, then
columns) moves the same numbers as fancy indexing in about a third of its time on the filter's
matrices (a few hundred columns); with many short runs fancy indexing is used. The same for
the columns of the observations an update keeps after its gate (``C[:, idx]``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

MAX_RUNS = 32  # beyond (or under 16 indices per run), slice copies cost more than fancy indexing


def runs(idx: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Where the increasing ``idx`` (k,) breaks into runs of consecutive values: the positions
    in ``idx`` at which each run starts (r,) and stops (r,)."""
    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    return np.concatenate([[0], breaks]), np.concatenate([breaks, [idx.shape[0]]])


def _run_slices(idx: NDArray[np.int64]) -> list[tuple[slice, slice]] | None:
    """(source, destination) slices of the runs of ``idx``, or None when fancy indexing is
    cheaper (many runs for the size)."""
    start, stop = runs(idx)
    if start.shape[0] > MAX_RUNS or start.shape[0] * 16 > idx.shape[0]:
        return None
    first, last = idx[start].tolist(), idx[stop - 1].tolist()
    return [(slice(f, l + 1), slice(a, b)) for f, l, a, b in zip(first, last, start.tolist(), stop.tolist())]


def take_rows_cols(P: NDArray[np.float64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
    """``P[np.ix_(idx, idx)]`` (k, k), a new array, for strictly increasing indices ``idx`` (k,)
    into the square ``P`` (n, n)."""
    idx = np.asarray(idx, dtype=np.int64)
    k = idx.shape[0]
    pairs = _run_slices(idx) if k else None
    if pairs is None:
        return P[np.ix_(idx, idx)]
    rows = np.empty((k, P.shape[1]), dtype=P.dtype)
    for src, dst in pairs:
        rows[dst] = P[src]
    out = np.empty((k, k), dtype=P.dtype)
    for src, dst in pairs:
        out[:, dst] = rows[:, src]
    return out


def take_cols(C: NDArray[np.float64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
    """``C[:, idx]`` (m, k), a new array, for strictly increasing indices ``idx`` (k,)."""
    idx = np.asarray(idx, dtype=np.int64)
    pairs = _run_slices(idx) if idx.shape[0] else None
    if pairs is None:
        return C[:, idx]
    out = np.empty((C.shape[0], idx.shape[0]), dtype=C.dtype)
    for src, dst in pairs:
        out[:, dst] = C[:, src]
    return out
