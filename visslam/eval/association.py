"""Pairing a run's frames with the poses of an external truth file (pure functions).

By time stamp as evo does it (``evo.core.sync.associate_trajectories``, nearest time): for every
stamp of the shorter of the two sequences, the nearest stamp of the other within ``max_dt``
(a tie goes to the earlier stamp); stamps without a partner are left out. Or by frame index:
truth pose k belongs to run frame k (KITTI poses without a times file).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError

DEFAULT_MAX_DT_S = 0.01  # evo's t_max_diff
# A times file whose first value is below this is read as relative to the sequence start.
RELATIVE_TIME_LIMIT_S = 1.0


def nearest_stamps(stamps_s: NDArray, reference_s: NDArray, max_dt_s: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """For every stamp, the index of the nearest reference stamp within ``max_dt_s``.

    Parameters
    ----------
    stamps_s : (A,) increasing
    reference_s : (B,) increasing, B >= 1
    max_dt_s : largest accepted ``|stamp - reference|`` (s), >= 0

    Returns
    -------
    i : (P,) indices into ``stamps_s`` that found a partner, increasing
    j : (P,) the partner's index into ``reference_s`` (the earlier one on a tie)
    """
    a = np.asarray(stamps_s, dtype=np.float64)
    b = np.asarray(reference_s, dtype=np.float64)
    up = np.minimum(np.searchsorted(b, a, side="right"), b.size - 1)
    d_up = b[up] - a  # negative only past the last reference stamp, where `up` is the nearest
    d_lo = np.where(up > 0, a - b[np.maximum(up - 1, 0)], np.inf)
    take_up = (d_up <= max_dt_s) & (d_up < d_lo)
    take_lo = ~take_up & (d_lo <= max_dt_s) & (d_lo <= d_up)
    inside = (a >= b[0] - max_dt_s) & (a <= b[-1] + max_dt_s)
    ok = inside & (take_up | take_lo)
    i = np.flatnonzero(ok)
    j = np.where(take_up[i], up[i], up[i] - 1)
    return i.astype(np.int64), j.astype(np.int64)


def associate_by_time(run_stamps_s: NDArray, truth_stamps_s: NDArray,
                      max_dt_s: float = DEFAULT_MAX_DT_S) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Run frames and truth rows paired by nearest time stamp, as evo's ``associate_trajectories``
    (evo_ape with the truth as reference): it starts from the sequence with fewer stamps (the run
    when both have as many), so none of that one's stamps is used twice.

    Parameters
    ----------
    run_stamps_s : (N,) the run's frame times, increasing
    truth_stamps_s : (K,) the truth's time stamps, increasing
    max_dt_s : largest accepted time difference (s)

    Returns
    -------
    frames : (P,) run frame of each pair
    rows : (P,) truth row of each pair, in the order of the shorter sequence
    """
    if not max_dt_s >= 0 or not np.isfinite(max_dt_s):
        raise ConfigError(f"max dt must be a finite number >= 0 s, got {max_dt_s}")
    run = np.asarray(run_stamps_s, dtype=np.float64)
    truth = np.asarray(truth_stamps_s, dtype=np.float64)
    if run.size == 0 or truth.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if run.size <= truth.size:
        frames, rows = nearest_stamps(run, truth, max_dt_s)
    else:
        rows, frames = nearest_stamps(truth, run, max_dt_s)
    return frames, rows


def associate_by_index(n_run: int, n_truth: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Truth row k belongs to run frame k, for k below both counts.

    Returns
    -------
    frames, rows : (min(n_run, n_truth),) the same indices
    """
    k = np.arange(min(int(n_run), int(n_truth)), dtype=np.int64)
    return k, k.copy()


def relative_times_offset(times_s: NDArray, run_stamps_s: NDArray) -> float:
    """The offset to add to a times file's stamps to put them on the run's clock.

    A KITTI ``times.txt`` counts from the sequence start (first value ~0), while the course
    files carry UNIX time: when the times start below :data:`RELATIVE_TIME_LIMIT_S` and the
    run's do not, the offset is the run's first time stamp (truth frame 0 = run frame 0);
    otherwise 0.

    Parameters
    ----------
    times_s : (K,) the times file's values
    run_stamps_s : (N,) the run's frame times

    Returns
    -------
    offset in seconds
    """
    t = np.asarray(times_s, dtype=np.float64)
    run = np.asarray(run_stamps_s, dtype=np.float64)
    if t.size == 0 or run.size == 0:
        return 0.0
    if abs(t[0]) < RELATIVE_TIME_LIMIT_S and abs(run[0]) >= RELATIVE_TIME_LIMIT_S:
        return float(run[0])
    return 0.0
