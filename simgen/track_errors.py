"""Tracker-like pixel errors along each track (``[track_errors]``, off by default).

A real tracker's error is not drawn afresh at every frame (docs/track-errors.md): it drifts
along the track, has heavy tails, and now and then the feature slides onto another point and
stays there. Per observation of a track at age ``a`` (frames since its first observation),
channel ``c`` of ``[uL, vL, uR, vR]``:

- white: ``w = white_sigma_px[c] * Z_c / sqrt(V / nu)``, ``Z`` standard normal, ``V ~ chi2(nu)``
  one per observation (a multivariate Student-t; ``nu = 0``: ``V / nu = 1``, Gaussian);
- drift: ``d(0) = 0``, ``d(a) = phi d(a - 1) + drift_step_px[c] * E_c(a)``, ``E`` standard normal
  (or Student-t with ``drift_dof``, made like the white part's);
- left/right: the right channels' standard draws are ``rho Z_left + sqrt(1 - rho^2) Z_own``
  (``rho = lr_correlation`` of u and v), for ``Z`` and ``E`` alike;
- jumps: at age ``a >= 1`` with probability ``h(a) = min(1, rate * a^growth)`` the left pixel
  steps by a length ``jump_min_px + Exp(jump_scale_px)`` in a uniform direction, the right one by
  the same minus a disparity change ``N(0, jump_disparity_sigma_px^2)`` in u; the offsets add up
  and stay for the rest of the track.

Everything is drawn at once from the ``track_errors`` stream over all observations sorted by
column then frame, so the cost is linear in the number of observations (the drift's recursion
runs over ages, vectorised over the tracks alive at each).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from simgen.scenario import TrackErrorsConfig


def track_order(frame: NDArray[np.int64], column: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Rows sorted by column then frame, and the age of each row in that order.

    Parameters
    ----------
    frame, column : (P,) observations (each column one contiguous run of frames)

    Returns
    -------
    order : (P,) indices of the rows sorted by (column, frame)
    age : (P,) frames since the column's first observation, of ``rows[order]``
    """
    order = np.lexsort((frame, column))
    f, c = frame[order], column[order]
    start = np.ones(c.shape[0], dtype=bool)
    start[1:] = c[1:] != c[:-1]
    first = np.maximum.accumulate(np.where(start, np.arange(c.shape[0]), 0))  # row of each track's start
    return order, f - f[first]


def segment_cumsum(x: NDArray, age: NDArray[np.int64]) -> NDArray:
    """Cumulative sum of ``x`` (P, ...) restarted at every track start (``age == 0``)."""
    cs = np.cumsum(x, axis=0)
    start = age == 0
    idx = np.maximum.accumulate(np.where(start, np.arange(age.shape[0]), 0))
    return cs - (cs[idx] - x[idx])  # minus the running sum just before each track's start


def ar1_along(step: NDArray[np.float64], age: NDArray[np.int64], phi: float) -> NDArray[np.float64]:
    """``d(0) = 0``, ``d(a) = phi d(a - 1) + step(a)`` along each track, rows sorted by track.

    ``phi = 1`` is a restarted cumulative sum; otherwise the recursion runs once per age over
    all tracks of that age (O(P) work in all)."""
    step = np.where((age == 0)[:, None], 0.0, step)
    if phi == 1.0:
        return segment_cumsum(step, age)
    d = np.zeros_like(step)
    by_age = np.argsort(age, kind="stable")
    bounds = np.searchsorted(age[by_age], np.arange(int(age.max(initial=0)) + 2))
    for a in range(1, bounds.size - 1):
        rows = by_age[bounds[a]:bounds[a + 1]]
        d[rows] = phi * d[rows - 1] + step[rows]
    return d


def correlate_right(z: NDArray[np.float64], rho: tuple[float, float]) -> NDArray[np.float64]:
    """(P, 4) standard draws with channel 2 (uR) and 3 (vR) correlated ``rho`` with 0 and 1."""
    out = z.copy()
    for right, left, r in ((2, 0, rho[0]), (3, 1, rho[1])):
        out[:, right] = r * z[:, left] + np.sqrt(1.0 - r * r) * z[:, right]
    return out


def jump_hazard(cfg: TrackErrorsConfig, age: NDArray[np.int64]) -> NDArray[np.float64]:
    """(P,) probability of a jump between age ``a - 1`` and ``a`` (0 at ``a = 0``)."""
    a = age.astype(np.float64)
    h = cfg.jump_rate_per_frame * np.power(np.maximum(a, 1.0), cfg.jump_rate_growth)
    return np.where(age > 0, np.minimum(h, 1.0), 0.0)


def track_errors(
    cfg: TrackErrorsConfig, frame: NDArray[np.int64], column: NDArray[np.int64], rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The model's pixel errors of observations ``frame``, ``column`` (P,) (see the module doc).

    Returns
    -------
    error : (P, 4) px to add to ``uL, vL, uR, vR``, rows as given
    jumped : (P,) the observation carries a jump offset (at or after its track's first jump)
    """
    P = frame.shape[0]
    order, age = track_order(np.asarray(frame), np.asarray(column))
    # every draw is made whenever the model is on, so switching one part does not move another's
    z = correlate_right(rng.standard_normal((P, 4)), cfg.lr_correlation)
    v = rng.chisquare(cfg.white_dof, P) / cfg.white_dof if cfg.white_dof > 0 else None
    e = correlate_right(rng.standard_normal((P, 4)), cfg.lr_correlation)
    u_jump = rng.random(P)
    length = cfg.jump_min_px + rng.exponential(1.0, P) * cfg.jump_scale_px
    angle = rng.uniform(0.0, 2.0 * np.pi, P)
    d_disp = rng.standard_normal(P) * cfg.jump_disparity_sigma_px
    if cfg.drift_dof > 0:  # drawn last: a file without it keeps every other draw
        e /= np.sqrt(rng.chisquare(cfg.drift_dof, P) / cfg.drift_dof)[:, None]

    white = z * np.asarray(cfg.white_sigma_px)
    if v is not None:
        white /= np.sqrt(v)[:, None]
    drift = ar1_along(e * np.asarray(cfg.drift_step_px), age, float(cfg.drift_ar))
    is_jump = u_jump < jump_hazard(cfg, age)
    du, dv = length * np.cos(angle), length * np.sin(angle)
    steps = np.where(is_jump[:, None], np.stack([du, dv, du - d_disp, dv], axis=1), 0.0)
    offset = segment_cumsum(steps, age)
    jumped = segment_cumsum(is_jump.astype(np.int64), age) > 0

    error = np.empty((P, 4))
    error[order] = white + drift + offset
    flag = np.empty(P, dtype=bool)
    flag[order] = jumped
    return error, flag


def equivalent_noise(z: NDArray[np.float64], z_true: NDArray[np.float64],
                     mismatch: NDArray[np.bool_]) -> tuple[NDArray[np.float64], float]:
    """The ``noise_*`` a file with tracker-like errors states, as ``visslam track`` states its own:
    the robust sigma (1.4826 MAD) per channel of ``z - z_true`` (P, 4) over the observations that
    are not ``mismatch`` (P,) (jumped or outliers), and the share of those that are.

    No white sigma matches a drifting error; this is what a front end measured against its truth
    would write, so a filter reading the file's noise gets a sensible, not a matched, value."""
    from visslam.eval.pixel_errors import robust_sigma

    e = (z - z_true)[~mismatch]
    if e.shape[0] == 0:
        return np.zeros(4), float(np.mean(mismatch)) if mismatch.size else 0.0
    return np.array([robust_sigma(e[:, c]) for c in range(4)]), float(np.mean(mismatch))


def row_check(frame: NDArray[np.int64], column: NDArray[np.int64], z: NDArray[np.float64],
              max_row_diff_px: float) -> NDArray[np.bool_]:
    """(P,) the observations before each track's first ``|vL - vR| > max_row_diff_px``: a tracker
    whose right match fails its row check ends the track there (``[track_errors] max_row_diff_px``).

    Parameters
    ----------
    frame, column : (P,) observations
    z : (P, 4) their pixels ``[uL, vL, uR, vR]``
    """
    order, age = track_order(np.asarray(frame), np.asarray(column))
    bad = np.abs(z[order, 1] - z[order, 3]) > max_row_diff_px
    ended = segment_cumsum(bad.astype(np.int64), age) > 0
    keep = np.empty(frame.shape[0], dtype=bool)
    keep[order] = ~ended
    return keep
