"""Each observation's pixel noise: constant, or growing with the track's age.

A tracker's feature drifts along its track (Lucas-Kanade: a random walk of the point, docs/
track-errors.md), so an observation at age ``a`` (frames since the track's first observation)
is off its point by the white noise plus ``a`` drift steps. Modelled as independent per
observation, its variance is

    V(a) = V + a diag(s^2),   s = age_step_px (4,) per channel uL, vL, uR, vR,

``observation_noise = "age"`` (``"constant"``: ``V`` for every observation, the course's model).
This is the marginal variance of the drift; its correlation along the track is not modelled
(the filter still takes consecutive observations as independent), so it widens the innovation
covariance of old observations without making the filter consistent under drift. The step is
an input (from the doctor's pixel sigmas over two time scales, or a fit of the tracks,
``simgen.fit_tracks``), never read from the ground truth.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError

OBSERVATION_NOISES = ("constant", "age")


def check(name: object, age_step_px: object) -> tuple[float, float, float, float]:
    """The validated ``age_step_px`` (1 value broadcast to 4) for the model ``name``; raises
    :class:`ConfigError` on an unknown name or a step that is not 1 or 4 finite numbers in [0, 100]."""
    if not isinstance(name, str) or name not in OBSERVATION_NOISES:
        raise ConfigError(f"observation_noise must be one of {', '.join(OBSERVATION_NOISES)}, got {name!r}")
    try:
        if isinstance(age_step_px, (bool, str)) or (isinstance(age_step_px, (list, tuple))
                                                    and any(isinstance(x, (bool, str)) for x in age_step_px)):
            raise TypeError
        v = np.asarray(age_step_px, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f"age_step_px must be 1 or 4 numbers, got {age_step_px!r}") from None
    if v.size == 1:
        v = np.repeat(v, 4)
    if v.size != 4 or not np.all(np.isfinite(v)) or np.any(v < 0) or np.any(v > 100):
        raise ConfigError(f"age_step_px must be 1 or 4 finite numbers in [0, 100] px, got {v.tolist()}")
    return tuple(float(x) for x in v)


def age_variance(pixel_variance: NDArray[np.float64], age: NDArray[np.int64],
                 age_step_px: tuple[float, ...]) -> NDArray[np.float64]:
    """(L, 4) ``V + a diag(s^2)`` for observations of track ages ``age`` (L,) (>= 0)."""
    s2 = np.square(np.asarray(age_step_px, dtype=np.float64))
    return np.asarray(pixel_variance, np.float64) + np.maximum(age, 0)[:, None] * s2
