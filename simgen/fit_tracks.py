"""Fit ``[track_errors]`` (:mod:`simgen.track_errors`) to a file's tracks held against trusted poses.

Errors per observation come from one of two places:

- ``"truth"``: the file stores its noise-free pixels (``gt_features``, simgen with
  ``[track_errors]``): ``e = z - z_true``, exact, drift measured from 0 at each track's start;
- ``"landmarks"``: the file's true landmarks projected with its true poses (``visslam track``
  output: the landmark comes from the depth under the first left pixel), absolute but
  *anchored*: the left error at age 0 is 0 by construction, so those two channels' age-0 rows
  are left out of the moments, and the right channels' age-0 rows (the first stereo match's own
  error against the truth) carry the white part;
- ``"points"``: one world point per column (four or more observations) fitted by robust least
  squares with the given poses (:func:`fit_points`), ``e = z - projection``. The point absorbs a
  constant offset (and some of a slow drift), so only differences along a track are used.

From the errors, with rows sorted by column then frame and ``a`` the age:

1. jumps: a step of the left pixel longer than ``jump_threshold_px`` between consecutive frames
   that persists (the level two frames apart differs by as much on both sides, so a lone
   outlier is not one); the hazard ``h(a) = rate a^growth`` by Poisson maximum likelihood over
   the ages, the mean length beyond the threshold, the disparity change's spread;
2. with the jumps' steps removed, the drift and white part by robust moments: the MAD variance
   of ``e(a)`` (truth and landmarks) and of ``e(a + L) - e(a)``, L = 1..5, against the model's
   ``W + S (1 - phi^(2a)) / (1 - phi^2)`` and ``2 W + S [(1 - phi^(2L)) + (1 - phi^L)^2 (1 - phi^(2a))] / (1 - phi^2)``
   (least squares on their logarithms, weighted by the counts; ``phi`` in [0.5, 1]: a faster
   decaying drift cannot be told from the white part);
3. tails: the ratio of the 99th to the 75th percentile of ``|e(0)|`` (truth) or of
   ``|e(1) - e(0)|`` (points), standardised, matched to the same statistic of Student-t draws; it
   goes to ``white_dof``, or to ``drift_dof`` when the white part is small beside the steps
   (differences only); anchored (landmarks): ``white_dof`` from the right channels' ``e(0)``,
   ``drift_dof`` from the left's first step ``e(1) - e(0) = e(1)`` (one draw, not a difference);
4. left/right correlation: ``r = (s+^2 - s-^2) / (s+^2 + s-^2)`` with ``s+-`` the robust sigmas of
   the standardised lag-1 steps' sum and difference (blind to a tail); the model's ``rho`` acts
   on the white and the drift draws alike, so ``rho = r sqrt((S_l + 2 W_l)(S_r + 2 W_r)) /
   (sqrt(S_l S_r) + 2 sqrt(W_l W_r))`` (= r when left and right have the same sigmas; a white
   part on one side only, as a front end's right match has, no longer reads as a drift
   decorrelation).

Uses the poses it is given by design (a study or ``simgen twin``, never a filter default).
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares, minimize_scalar

from simgen.scenario import TrackErrorsConfig
from simgen.track_errors import segment_cumsum, track_order
from visslam.core.stereo import observe, triangulate
from visslam.io.dataset import Dataset

MAD_TO_SIGMA = 1.4826
MAX_LAG = 5  # differences e(a + L) - e(a) used, L = 1..MAX_LAG
MAX_AGE = 40  # moment groups by start age up to this
MIN_GROUP = 30  # observations a moment group needs
_TAIL_P = (0.75, 0.99)
METHODS = ("auto", "truth", "points", "landmarks")
JUMP_SIGMAS = 5.0  # the jump threshold in robust sigmas of the lag-1 steps, at least
WHITE_FLOOR_PX = 1e-3  # a white sigma below this is the fit's bound (variance 1e-10), read as 0
PHI_MIN = 0.5  # below it a drift is white noise at the frame scale (phi = 0: the same thing)


def fit_points(dataset: Dataset, world_T_imu: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One world point per column (>= 4 observations, two of them triangulable) with the poses.

    Parameters
    ----------
    dataset : its camera and observations (frames beyond ``world_T_imu`` are left out)
    world_T_imu : (n, 4, 4) trusted IMU poses of frames 0..n-1

    Returns
    -------
    m_world : (M, 3) fitted points, NaN where not fitted
    residual : (P, 4) ``projection - observation`` of the observations, NaN where not fitted
    """
    cam, o = dataset.camera, dataset.observations
    n = min(world_T_imu.shape[0], o.n_frames)
    world_T_cam = world_T_imu[:n] @ cam.imu_T_cam
    tri = triangulate(cam, o.z_px, 2.0)
    m = np.full((o.n_landmarks, 3), np.nan)
    res = np.full((len(o), 4), np.nan)
    inside = np.flatnonzero(o.frame < n)
    order = inside[np.argsort(o.landmark[inside], kind="stable")]
    bounds = np.searchsorted(o.landmark[order], np.arange(o.n_landmarks + 1))
    for j in range(o.n_landmarks):
        rows = order[bounds[j]:bounds[j + 1]]
        ok = tri.valid[rows]
        if rows.size < 4 or ok.sum() < 2:
            continue
        Tc, Ti = world_T_cam[o.frame[rows]], world_T_imu[o.frame[rows]]
        guess = np.median(np.einsum("pij,pj->pi", Tc[ok, :3, :3], tri.m_cam[rows][ok]) + Tc[ok, :3, 3], axis=0)

        def residual(x, rows=rows, Ti=Ti):
            return (observe(cam, Ti, np.broadcast_to(x, (rows.size, 3))) - o.z_px[rows]).ravel()

        sol = least_squares(residual, guess, loss="soft_l1", f_scale=1.0, max_nfev=50)
        m[j] = sol.x
        res[rows] = residual(sol.x).reshape(-1, 4)
    return m, res


def track_residuals(dataset: Dataset, world_T_imu: NDArray, method: str = "auto") -> tuple[NDArray, bool]:
    """(P, 4) errors ``z - true`` (NaN where unknown) and whether they are absolute (from stored
    true pixels) or relative to a fitted point. ``method``: "auto" (truth when stored), "truth", "points",
    "landmarks" (the file's true landmarks projected with its true poses, as ``visslam features`` does:
    for ``visslam track`` output, whose first left pixel defines the landmark: absolute, but the left
    error at age 0 is 0 by construction, see :func:`fit_track_errors`)."""
    gt = dataset.ground_truth
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "landmarks":
        from visslam.eval.pixel_errors import pixel_errors

        if gt is None:
            raise ValueError("method 'landmarks' needs the file's ground truth (gt_world_T_imu, gt_landmarks)")
        pe = pixel_errors(replace(dataset, ground_truth=replace(gt, z_px=None)))
        return np.where(pe.in_front[:, None], pe.error_px, np.nan), True
    if method in ("auto", "truth") and gt is not None and gt.z_px is not None:
        return dataset.observations.z_px - gt.z_px, True
    if method == "truth":
        raise ValueError("method 'truth' needs the file's noise-free pixels (gt_features / gt_obs_features)")
    return -fit_points(dataset, world_T_imu)[1], False


def first_match_outlier_fraction(dataset: Dataset, threshold_px: float = 3.0) -> float:
    """Share of a tracked file's first observations whose right pixel is more than ``threshold_px``
    from the truth in u or v: the stereo matcher's gross errors (a ``visslam track`` file, method
    ``"landmarks"``: the left error at age 0 is 0 by construction, so the right one is the match's
    alone). They come at every age at about that rate (a wrong match is re-made from the previous
    disparity) and are not in the ``[track_errors]`` model: set ``[camera] outlier_fraction`` to it."""
    e, _ = track_residuals(dataset, np.zeros((0, 4, 4)), "landmarks")
    o = dataset.observations
    ok = np.all(np.isfinite(e), axis=1)
    _, age = track_order(o.frame[ok], o.landmark[ok])
    order, _ = track_order(o.frame[ok], o.landmark[ok])
    first = e[ok][order][age == 0]
    return float(np.mean(np.any(np.abs(first[:, 2:]) > threshold_px, axis=1))) if first.size else 0.0


def robust_var(x: NDArray) -> float:
    """MAD-based variance (a Gaussian's sigma^2), NaN for an empty input."""
    if x.size == 0:
        return float("nan")
    return float((MAD_TO_SIGMA * np.median(np.abs(x - np.median(x)))) ** 2)


def detect_jumps(e: NDArray, age: NDArray[np.int64], threshold_px: float) -> NDArray[np.bool_]:
    """(P,) rows (sorted by track) where the left pixel steps by more than ``threshold_px`` and
    the new level persists: ``|e(a) - e(a-2)|`` and ``|e(a+1) - e(a-1)|`` are as long (when those
    rows exist), so a lone outlier is not a jump."""
    P = e.shape[0]
    left = e[:, :2]

    def dist(lag_a: int, lag_b: int) -> NDArray:
        """|e(i + lag_a) - e(i - lag_b)| where both rows are in the same track, else +inf."""
        out = np.full(P, np.inf)
        i = np.arange(P)
        lo, hi = i - lag_b, i + lag_a
        ok = (lo >= 0) & (hi < P) & (age >= lag_b)
        ok[ok] &= age[hi[ok]] == age[ok] + lag_a
        out[ok] = np.hypot(*(left[hi[ok]] - left[lo[ok]]).T)
        return out

    step = dist(0, 1)
    step[age == 0] = 0.0
    after = dist(1, 1)  # a last row has no next one: a jump there cannot be told from an outlier
    return (step > threshold_px) & (dist(0, 2) > threshold_px) & (after > threshold_px) & np.isfinite(after)


def _hazard_fit(n_at: NDArray, j_at: NDArray) -> tuple[float, float]:
    """Poisson ML of ``h(a) = rate a^growth`` from observations ``n_at[a]`` and jumps ``j_at[a]``."""
    a = np.arange(n_at.size, dtype=np.float64)
    use = (a >= 1) & (n_at > 0)
    a, n, j = a[use], n_at[use], j_at[use]
    if j.sum() == 0:
        return 0.0, 0.0

    def nll(g: float) -> float:
        r = j.sum() / np.sum(n * a**g)
        mu = r * n * a**g
        return float(np.sum(mu - j * np.log(mu)))

    g = float(minimize_scalar(nll, bounds=(0.0, 4.0), method="bounded").x)
    return float(j.sum() / np.sum(n * a**g)), g


def _tail_ratio(x: NDArray) -> float:
    a = np.abs(x[np.isfinite(x)])
    if a.size < MIN_GROUP:
        return float("nan")
    q = np.quantile(a, _TAIL_P)
    return float(q[1] / q[0]) if q[0] > 0 else float("nan")


@lru_cache(maxsize=2)
def _tail_table(difference: bool) -> tuple[NDArray, NDArray]:
    """The tail ratio of Student-t draws (or of the difference of two) over a dof grid; fixed seed."""
    rng = np.random.default_rng(20240517)
    dofs = np.concatenate([np.arange(1.0, 10.0, 0.25), np.arange(10.0, 60.0, 2.0)])
    ratios = []
    for nu in dofs:
        x = rng.standard_t(nu, (2, 200_000))
        ratios.append(_tail_ratio(x[0] - x[1] if difference else x[0]))
    return dofs, np.array(ratios)


def fit_dof(x: NDArray, difference: bool) -> float:
    """Student-t dof whose tail ratio matches ``x`` (0 = Gaussian: no heavier than a dof-60 t)."""
    r = _tail_ratio(x)
    dofs, ratios = _tail_table(difference)
    if not np.isfinite(r) or r <= ratios[-1]:
        return 0.0
    if r >= ratios[0]:
        return 1.0
    return float(np.interp(r, ratios[::-1], dofs[::-1]))  # the ratio falls with the dof


def _robust_corr(x: NDArray, y: NDArray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    sx, sy = np.sqrt(robust_var(x)), np.sqrt(robust_var(y))
    if not (sx > 0 and sy > 0):
        return 0.0
    p, m = robust_var(x / sx + y / sy), robust_var(x / sx - y / sy)
    return float(np.clip((p - m) / (p + m), 0.0, 1.0))


def _moment_groups(e: NDArray, age: NDArray, absolute: bool,
                   anchored: bool = False) -> list[tuple[int, int, int, NDArray]]:
    """(a, L, count, robust var per channel (4,)) groups: L = 0 is e(a) itself (absolute only);
    ``anchored``: the left channels' e(0) is NaN (0 by construction, not a white part's draw)."""
    P = e.shape[0]
    groups = []
    for L in range(0 if absolute else 1, MAX_LAG + 1):
        i = np.arange(P - L)
        same = age[i + L] == age[i] + L
        d = (e[i + L] - e[i]) if L else e
        a_of = age[i] if L else age
        d, a_of = (d[same], a_of[same]) if L else (d, a_of)
        for a in range(MAX_AGE + 1):
            sel = d[a_of == a]
            sel = sel[np.all(np.isfinite(sel), axis=1)]
            if sel.shape[0] >= MIN_GROUP:
                v = np.array([robust_var(sel[:, c]) for c in range(4)])
                if anchored and L == 0 and a == 0:
                    v[:2] = np.nan
                groups.append((a, L, sel.shape[0], v))
    return groups


def _drift_fit(groups, absolute: bool) -> tuple[NDArray, NDArray, float]:
    """Least squares of the moment groups: white variance W (4,), step variance S (4,), phi.
    A NaN group variance (an anchored channel at age 0) is left out."""
    a = np.array([g[0] for g in groups], float)
    L = np.array([g[1] for g in groups], float)
    w = np.sqrt(np.array([g[2] for g in groups], float))
    v = np.array([g[3] for g in groups])  # (G, 4)
    v = np.maximum(v, 1e-12)
    use = np.isfinite(v)
    v = np.where(use, v, 1.0)

    def model(x):
        W, S, phi = np.exp(x[:4]), np.exp(x[4:8]), x[8]
        p2 = phi * phi
        def geo(n):  # sum_{i < n} phi^(2i)
            return n if phi >= 1.0 - 1e-9 else (1.0 - p2**n) / (1.0 - p2)
        vd_a = geo(a)
        lagged = geo(L) + (1.0 - phi**L) ** 2 * vd_a
        m = np.where(L[:, None] == 0, W + S * vd_a[:, None], 2.0 * W + S * lagged[:, None])
        return m

    def resid(x):
        return np.where(use, (np.log(model(x)) - np.log(v)) * w[:, None], 0.0).ravel()

    v0 = np.median(v[L == 1], axis=0) if np.any(L == 1) else np.median(v, axis=0)
    best = None
    for phi0 in (0.6, 0.9, 0.99):
        x0 = np.concatenate([np.log(v0 / 3), np.log(v0 / 3), [phi0]])
        lo = np.concatenate([np.full(8, np.log(1e-10)), [PHI_MIN]])
        hi = np.concatenate([np.full(8, np.log(1e6)), [1.0]])
        sol = least_squares(resid, np.clip(x0, lo + 1e-9, hi - 1e-9), bounds=(lo, hi))
        if best is None or sol.cost < best.cost:
            best = sol
    x = best.x
    return np.exp(x[:4]), np.exp(x[4:8]), float(x[8])


def _white_corrected(r: float, w_l: float, w_r: float, s_l: float, s_r: float) -> float:
    """The model's ``rho`` from the lag-1 steps' correlation ``r``: steps ``E + w(a) - w(a-1)``
    with variances ``S + 2 W`` per side and covariance ``rho (sqrt(S_l S_r) + 2 sqrt(W_l W_r))``."""
    den = np.sqrt(s_l * s_r) + 2.0 * np.sqrt(w_l * w_r)
    if not den > 0:
        return r
    return float(np.clip(r * np.sqrt((s_l + 2.0 * w_l) * (s_r + 2.0 * w_r)) / den, 0.0, 1.0))


def _sig(x: float, lo: float = 0.0, hi: float = np.inf) -> float:
    """Clipped to a field's range and rounded to 4 significant digits (a readable TOML value)."""
    return float(f"{min(max(float(x), lo), hi):.4g}")


def fit_track_errors(dataset: Dataset, world_T_imu: NDArray, *, method: str = "auto",
                     jump_threshold_px: float = 3.0, skip_frames: NDArray | None = None) -> TrackErrorsConfig:
    """Fit the ``[track_errors]`` model to ``dataset``'s tracks (see the module doc).

    Parameters
    ----------
    dataset : its camera (extrinsic as given: fix a course file's first, see
        ``visslam.filter.run.resolve_extrinsic``) and observations
    world_T_imu : (n, 4, 4) truth or trusted IMU poses of frames 0..n-1 (unused with stored true pixels)
    method : "auto" (stored true pixels when the file has them, else fitted points), "truth", "points",
        "landmarks" (``visslam track`` output: its true landmarks, the left error 0 at age 0)
    jump_threshold_px : a persistent left step longer than this is a jump (raised to JUMP_SIGMAS robust
        sigmas of the lag-1 steps where the white noise is that large)
    skip_frames : frames whose step from the previous frame is not a jump and not counted as a chance
        of one: the course files' repeated frames (``visslam doctor``'s pairs (k, k+1): pass k + 1 and
        k + 2), whose steps the ``repeated_frame_fraction`` quirk models; on 0027 they are 48 % and 7 %
        of the persistent steps (the tracks stay a frame behind after a repeat)

    Returns
    -------
    TrackErrorsConfig with every component fitted; its white part stands for all the white noise
    (use it with ``[camera] noise_sigma_px = 0``).
    """
    e_all, absolute = track_residuals(dataset, np.asarray(world_T_imu, float), method)
    o = dataset.observations
    keep = np.flatnonzero(np.all(np.isfinite(e_all), axis=1))
    order, age = track_order(o.frame[keep], o.landmark[keep])
    e = e_all[keep][order]
    # ages restart where a column's rows are not consecutive frames (a row left out)
    # a step of the white noise must not read as a jump: the threshold is at least JUMP_SIGMAS
    # robust sigmas of a left channel's lag-1 step (a 2-D Gaussian step passes 5 sigma once in 3e5)
    lag = np.flatnonzero(age[1:] == age[:-1] + 1) + 1
    if lag.size:
        step_sigma = max(np.sqrt(robust_var(e[lag, c] - e[lag - 1, c])) for c in (0, 1))
        threshold = max(jump_threshold_px, JUMP_SIGMAS * float(step_sigma))
    else:
        threshold = jump_threshold_px
    jump = detect_jumps(e, age, threshold)
    skipped = (np.isin(o.frame[keep][order], np.asarray(skip_frames, np.int64)) if skip_frames is not None
               else np.zeros(age.size, dtype=bool))
    jump &= ~skipped
    steps = np.zeros_like(e)
    steps[1:][jump[1:]] = (e[1:] - e[:-1])[jump[1:]]
    clean = e - segment_cumsum(steps, age)

    A = int(age.max(initial=0)) + 1
    has_next = np.zeros(age.size, dtype=bool)
    has_next[:-1] = age[1:] == age[:-1] + 1
    n_at = np.bincount(age[has_next & ~skipped], minlength=A).astype(float)  # rows where a jump could be seen
    j_at = np.bincount(age[jump], minlength=A).astype(float)
    rate, growth = _hazard_fit(n_at, j_at)
    d_left = np.hypot(steps[jump, 0], steps[jump, 1])
    scale = float(np.mean(d_left) - threshold) if d_left.size else 5.0  # exponential: memoryless
    if threshold > jump_threshold_px and scale > 0:  # the jumps between the two thresholds, unseen
        rate *= float(np.exp((threshold - jump_threshold_px) / scale))
    lag1 = np.flatnonzero(age[1:] == age[:-1] + 1) + 1
    dd = clean[lag1] - clean[lag1 - 1]
    disp_jump = robust_var(steps[jump, 0] - steps[jump, 2]) if d_left.size >= 5 else 0.0
    disp_sigma = np.sqrt(max(0.0, disp_jump - robust_var(dd[:, 0] - dd[:, 2]))) if d_left.size >= 5 else 0.0

    def tail_dof(x: NDArray, difference: bool) -> float:  # (n, 2) draws, each channel standardised
        spread = np.sqrt([robust_var(x[:, 0]), robust_var(x[:, 1])])
        return fit_dof((x / spread).ravel(), difference) if np.all(spread > 1e-9) else 0.0

    anchored = method == "landmarks"
    W, S, phi = _drift_fit(_moment_groups(clean, age, absolute, anchored), absolute)
    from scipy.stats import norm, t

    if anchored:  # the right match's own error at age 0 (the left's is 0); the left's first step is the drift's
        first_right = clean[age == 0][:, 2:]  # without the gross errors (first_match_outlier_fraction)
        white_dof = tail_dof(first_right[np.all(np.abs(first_right) <= jump_threshold_px, axis=1)], False)
        drift_dof = tail_dof(dd[age[lag1] == 1][:, :2], False)
    else:
        x_tail = clean[age == 0] if absolute else dd[age[lag1] == 1]  # the white part alone, or its first step
        dof = tail_dof(x_tail[:, :2], not absolute)
        # the tails go where the spread is: to the white part, or to the steps when the white part is
        # negligible beside them (differences only: the first step's tails are the steps')
        drift_tails = (not absolute) and W.sum() < 0.25 * S.sum()
        white_dof, drift_dof = (0.0, dof) if drift_tails else (dof, 0.0)

    def k(nu):  # a t's MAD sigma over its scale
        return t.ppf(0.75, nu) / norm.ppf(0.75) if nu > 0 else 1.0

    white = np.sqrt(W) / k(white_dof)
    white[white < WHITE_FLOOR_PX] = 0.0  # the least squares' lower bound: nothing was measured
    step = np.sqrt(S) / k(drift_dof)
    if np.all(step < 0.01):  # no drift: its coefficient means nothing, say "random walk" as the default
        step, phi = np.zeros(4), 1.0
    rho = tuple(_white_corrected(_robust_corr(dd[:, c], dd[:, c + 2]), W[c], W[c + 2], S[c], S[c + 2])
                for c in (0, 1))
    return replace(
        TrackErrorsConfig(),
        white_sigma_px=tuple(_sig(x, 0, 1e3) for x in white),
        white_dof=0.0 if white_dof == 0 else _sig(white_dof, 1.0, 1e4),
        drift_dof=0.0 if drift_dof == 0 else _sig(drift_dof, 1.0, 1e4),
        drift_step_px=tuple(_sig(x, 0, 1e2) for x in step),
        drift_ar=_sig(phi, 0.0, 1.0),
        lr_correlation=(_sig(rho[0], 0, 1), _sig(rho[1], 0, 1)),
        jump_rate_per_frame=_sig(rate, 0, 1),
        jump_rate_growth=_sig(growth, 0, 4),
        jump_min_px=_sig(jump_threshold_px, 0, 1e4) if rate > 0 else TrackErrorsConfig.jump_min_px,
        jump_scale_px=_sig(max(scale, 0.0), 0, 1e4),
        jump_disparity_sigma_px=_sig(disp_sigma, 0, 1e3),
    )
