"""Sensor noise: IMU twist noise and biases, pixel noise, outlier mismatches.

Conventions a filter can match (stored in the file's ``noise_*`` keys):

- measured twist column k = true twist + bias_k + N(0, diag(sigma_v^2, sigma_w^2)), white
  per sample and axis, so the matched process noise is ``W_k = tau_k^2 diag(sigma_v^2, sigma_w^2)``;
- bias_k = constant + random walk ``b[k+1] = b[k] + sqrt(tau_k) N(0, q^2)``, or with a correlation
  time T a first-order Gauss-Markov process around the constant (:func:`gauss_markov`);
- each pixel channel uL, vL, uR, vR gets its own N(0, sigma_c^2) around the true projection;
- outliers replace the whole tuple by a random one inside both images with disparity >= minimum.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from simgen.scenario import CameraConfig, ImuConfig


def imu_bias(cfg: ImuConfig, tau_s: NDArray, rng: np.random.Generator) -> NDArray[np.float64] | None:
    """(N, 6) bias ``[b_v; b_w]`` per column, or None when the scenario has no bias.

    ``tau_s`` (N,) is the step of each column (last one 0)."""
    const = np.array(cfg.bias_v + cfg.bias_w)
    walk = np.array(cfg.bias_walk_v + cfg.bias_walk_w)
    if not np.any(const) and not np.any(walk):
        return None
    if cfg.bias_correlation_time_s > 0:
        return const + gauss_markov(walk, float(cfg.bias_correlation_time_s), tau_s, rng)
    steps = rng.standard_normal((tau_s.shape[0], 6)) * np.sqrt(tau_s)[:, None] * walk
    return const + np.concatenate([np.zeros((1, 6)), np.cumsum(steps[:-1], axis=0)])


def gauss_markov(q: NDArray, T_s: float, tau_s: NDArray, rng: np.random.Generator) -> NDArray[np.float64]:
    """(N, D) zero-mean first-order Gauss-Markov process ``dx = -x/T dt + q dW``, started stationary.

    Exact discretisation: ``x[k+1] = phi_k x[k] + sigma sqrt(1 - phi_k^2) n_k`` with
    ``phi_k = exp(-tau_k / T)`` and the stationary std ``sigma = q sqrt(T / 2)``; ``x[0] = sigma n``.
    As T grows it becomes the random walk of intensity ``q`` (the increment's variance
    ``sigma^2 (1 - phi^2) -> q^2 tau``).

    Parameters
    ----------
    q : (D,) intensity of the driving white noise (unit/sqrt(s))
    T_s : correlation time (s), > 0
    tau_s : (N,) step after each sample (the last one unused)
    rng : draws ``standard_normal((N, D))``, row 0 for ``x[0]``, row k + 1 for step k
    """
    n = rng.standard_normal((tau_s.shape[0], q.shape[0]))
    sigma = np.asarray(q, float) * np.sqrt(0.5 * T_s)
    phi = np.exp(-tau_s / T_s)
    drive = np.sqrt(-np.expm1(-2.0 * tau_s / T_s))  # sqrt(1 - phi^2), accurate for tau << T
    x = np.empty_like(n)
    x[0] = sigma * n[0]
    for k in range(tau_s.shape[0] - 1):
        x[k + 1] = phi[k] * x[k] + sigma * drive[k] * n[k + 1]  # x[k+1] = phi x[k] + w_k, w_k ~ N(0, sigma^2 (1 - phi^2))
    return x


def imu_measurements(
    u_true: NDArray, bias: NDArray | None, cfg: ImuConfig, rng: np.random.Generator
) -> NDArray[np.float64]:
    """(N, 6) measured twists: true (N, 6) + bias + white Gaussian noise."""
    sigma = np.array(cfg.noise_sigma_v + cfg.noise_sigma_w)
    noisy = u_true + rng.standard_normal(u_true.shape) * sigma
    return noisy if bias is None else noisy + bias


def pixel_noise(z_true: NDArray, sigma_px: NDArray, rng: np.random.Generator) -> NDArray[np.float64]:
    """(P, 4) observations: each channel plus its own N(0, sigma_c^2)."""
    return z_true + rng.standard_normal(z_true.shape) * sigma_px


def outliers(
    z: NDArray, cfg: CameraConfig, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Replace ``round(fraction * P)`` random observations (P, 4) by mismatches.

    A mismatch is a uniformly random left pixel, a disparity uniform between the minimum
    and that of the minimum depth (at most half the width), and a right pixel on the same
    row plus vR noise, all inside both images. Returns the new (P, 4) array and the
    (P,) outlier flags."""
    P = z.shape[0]
    flag = np.zeros(P, dtype=bool)
    n = round(cfg.outlier_fraction * P)
    if n == 0:
        return z, flag
    pick = rng.choice(P, n, replace=False)
    flag[pick] = True
    w, h = float(cfg.width_px), float(cfg.height_px)
    d_min = max(cfg.min_disparity_px, 1e-3)
    d_max = max(d_min, min(cfg.fx * cfg.baseline_m / cfg.min_depth_m, 0.5 * w))
    d = rng.uniform(d_min, d_max, n)
    uL = rng.uniform(d, w)
    vL = rng.uniform(0.0, h, n)
    vR = np.clip(vL + rng.standard_normal(n) * cfg.noise_sigma_px[3], 0.0, np.nextafter(h, 0.0))
    out = z.copy()
    out[pick] = np.stack([uL, vL, np.maximum(uL - d, 0.0), vR], axis=1)
    return out, flag
