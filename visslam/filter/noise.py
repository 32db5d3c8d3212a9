"""Noise the filter assumes: IMU twist noise -> process noise ``W``, pixel noise -> ``V``.

Matched to how a generator applies noise: the measured twist is the true one plus white
Gaussian noise ``N(0, sigma^2)`` per sample and axis, integrated over ``tau_k``, so the
right-perturbation error gains ``tau_k n_k`` per step and ``W_k = tau_k^2 diag(sigma_v^2,
sigma_w^2)``. Pixel noise is independent per channel ``[uL, vL, uR, vR]``: ``V = diag(sigma_px^2)``.

Precedence (later wins): documented defaults (real files carry no noise parameters) <- the
dataset's noise parameters <- a TOML file's ``[noise]`` table <- command-line flags.

Measured on the real files (SLAM, every feature, pixel and velocity defaults), the mean NIS
and the share of observations the gate rejects, by sigma_w (rad/s):

    sigma_w   0027.npz        03.npz
    0.02      6.5, 27 %       2.6, 15 %
    0.03      5.1, 15 %       2.0, 12 %
    0.04      4.0, 10 %       1.7,  9 %   <- default
    0.05      3.0,  8 %       1.4,  8 %

03.npz's innovations are heavy-tailed (median NIS 0.7 against 3.4 for chi-square 4), so no
single Gaussian sigma fits both its mean and its median. Data-driven candidates were tried and
not adopted: ``vL - vR`` is a per-track offset (lag-1 autocorrelation along tracks 0.91 and
0.96), not white pixel noise, and a v sigma from its spread (0.25 px) raises the NIS (0027:
7.9, 38 % rejected); the spread of vision-minus-gyro rotation rates is dominated by the vision
error (0.07-0.43 rad/s on ``kitti03_like``, whose gyro sigma is 0.005), so it does not measure
the gyro.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError
from visslam.io.dataset import Dataset

# Defaults for files without noise parameters (the real course files), KITTI-like driving at
# ~10 Hz: a twist noise of 0.3 m/s per sample, 1.5 px per pixel channel (sub-pixel feature
# tracks; |vL - vR| <= 1 px in the real files). sigma_w is the smallest value on a 0.01 rad/s
# grid for which SLAM's mean NIS is at most 4 on both real files (see the module docstring).
DEFAULT_SIGMA_LINEAR_VELOCITY = 0.3  # m/s, per axis
DEFAULT_SIGMA_ANGULAR_VELOCITY = 0.04  # rad/s, per axis
DEFAULT_SIGMA_PIXEL = 1.5  # px, per channel

_SIZES = {"sigma_linear_velocity": 3, "sigma_angular_velocity": 3, "sigma_pixel": 4}
# Largest accepted noise std per field (m/s, rad/s, px): beyond, squares and products overflow
# or the filter carries no information; far above any real sensor.
_MINIMUM = 1e-12  # smallest non-zero sigma
_MAXIMA = {"sigma_linear_velocity": 1e3, "sigma_angular_velocity": 1e2, "sigma_pixel": 1e4}


@dataclass(frozen=True)
class NoiseConfig:
    """Noise standard deviations the filter assumes.

    Attributes
    ----------
    sigma_linear_velocity : (3,) m/s per sample and axis, >= 0
    sigma_angular_velocity : (3,) rad/s per sample and axis, >= 0
    sigma_pixel : (4,) px for ``[uL, vL, uR, vR]``, > 0 (the innovation covariance must be PD)
    source : where the values came from ("defaults", "dataset", "toml", "cli", joined by "+")
    """

    sigma_linear_velocity: tuple[float, float, float] = (DEFAULT_SIGMA_LINEAR_VELOCITY,) * 3
    sigma_angular_velocity: tuple[float, float, float] = (DEFAULT_SIGMA_ANGULAR_VELOCITY,) * 3
    sigma_pixel: tuple[float, float, float, float] = (DEFAULT_SIGMA_PIXEL,) * 4
    source: str = "defaults"

    def __post_init__(self) -> None:
        for name, size in _SIZES.items():
            value = _as_vector(getattr(self, name), size, name)
            if name == "sigma_pixel" and np.any(value <= 0):
                raise ConfigError(f"noise field '{name}' must be > 0, got {value.tolist()}")
            object.__setattr__(self, name, tuple(float(x) for x in value))

    def process_noise(self, tau: float) -> NDArray[np.float64]:
        """Process noise ``W = tau^2 diag(sigma_v^2, sigma_w^2)`` (6, 6) of one step of ``tau`` s."""
        sigma = np.concatenate([self.sigma_linear_velocity, self.sigma_angular_velocity])
        return np.diag((tau * sigma) ** 2)

    @property
    def pixel_variance(self) -> NDArray[np.float64]:
        """(4,) diagonal of ``V``."""
        return np.square(np.asarray(self.sigma_pixel))

    def pixel_noise(self) -> NDArray[np.float64]:
        """Observation noise ``V = diag(sigma_px^2)`` (4, 4)."""
        return np.diag(self.pixel_variance)

    def with_overrides(self, overrides: Mapping[str, Any], source: str, origin: str | None = None) -> NoiseConfig:
        """A copy with the given fields replaced (scalars broadcast to every axis).

        ``source`` is recorded in :attr:`source`; ``origin`` (default ``source``) names where
        the values came from in error messages (a file and table, or the command line).
        """
        if not overrides:
            return self
        origin = origin or source
        unknown = set(overrides) - set(_SIZES)
        if unknown:
            raise ConfigError(f"{origin}: unknown noise field(s) {sorted(unknown)}; expected {sorted(_SIZES)}")
        try:
            values = {k: tuple(_as_vector(v, _SIZES[k], k)) for k, v in overrides.items()}
            return replace(self, **values, source=f"{self.source}+{source}")
        except ConfigError as exc:
            raise ConfigError(f"{origin}: {exc}") from None

    def describe(self) -> str:
        """One line for logs and the results' info."""
        def fmt(v: tuple[float, ...]) -> str:
            return "/".join(f"{x:g}" for x in v) if len(set(v)) > 1 else f"{v[0]:g}"
        return (f"sigma_v={fmt(self.sigma_linear_velocity)} m/s, sigma_w={fmt(self.sigma_angular_velocity)} rad/s, "
                f"sigma_px={fmt(self.sigma_pixel)} px ({self.source})")


def _as_vector(value: Any, size: int, name: str) -> NDArray[np.float64]:
    try:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"noise field '{name}' must be a number or a list of {size} numbers") from None
    if v.size == 1:
        v = np.repeat(v, size)
    if v.size != size or not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ConfigError(f"noise field '{name}' must be 1 or {size} finite numbers >= 0, got {v.tolist()}")
    if np.any(v > _MAXIMA[name]):
        raise ConfigError(f"noise field '{name}' must be <= {_MAXIMA[name]:g}, got {v.tolist()}")
    if np.any((v > 0) & (v < _MINIMUM)):  # its square's inverse (an information) would overflow
        raise ConfigError(f"noise field '{name}' must be 0 or >= {_MINIMUM:g}, got {v.tolist()}")
    return v


def from_dataset(ds: Dataset) -> NoiseConfig:
    """The dataset's own noise parameters when it has them, else the documented defaults.

    A generated file may have zero pixel noise (a noiseless scenario); ``V`` must stay PD, so
    a zero pixel sigma is raised to 1e-6 px (a noiseless filter is then effectively exact).
    """
    if ds.noise is None:
        return NoiseConfig()
    n = ds.noise
    return NoiseConfig(
        sigma_linear_velocity=tuple(np.asarray(n.sigma_linear_velocity, dtype=float)),
        sigma_angular_velocity=tuple(np.asarray(n.sigma_angular_velocity, dtype=float)),
        sigma_pixel=tuple(np.maximum(np.asarray(n.sigma_pixel, dtype=float), 1e-6)),
        source="dataset",
    )


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a config TOML file, naming the file on any error."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such config file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:  # TOML must be UTF-8
        raise ConfigError(f"{p}: not a valid TOML file ({exc})") from None


def noise_overrides_from_toml(doc: Mapping[str, Any], path: str | Path) -> dict[str, Any]:
    """The ``[noise]`` table of a parsed config file (may be absent)."""
    table = doc.get("noise", {})
    if not isinstance(table, Mapping):
        raise ConfigError(f"{path}: [noise] must be a table")
    return dict(table)
