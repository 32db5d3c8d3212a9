"""SLAM filter variants: one interface, chosen by name (``--filter``, ``[filter] variant``).

==========  ===============================================================================
``ekf``     the standard EKF of the course: right-perturbation pose error, Jacobians at the
            current estimates (:mod:`.ekf`)
``fej``     the same chart with first-estimate Jacobians: every Jacobian of a landmark at its
            first estimate, propagation at the predicted (pre-update) poses (:mod:`.fej`)
``inekf``   the invariant EKF (InEKF, RI-EKF): right-invariant error over the pose and the
            active landmarks, on SE_{1+K}(3) with Cartesian landmarks (:mod:`.inekf`); called
            ``iekf`` before (the name now refused: IEKF usually means the iterated EKF)
``msckf``   the multi-state constraint Kalman filter: a sliding window of right-invariant
            pose clones, features triangulated over their track and projected out; no map
            (:mod:`visslam.filter.msckf`)
==========  ===============================================================================

Every variant reports covariances in the harness's convention (pose: ``T_true = mu exp(xi^)``;
landmarks: ``m_true = m + e``), so NEES, plots and Monte Carlo treat them alike. Predict and
mapping modes are the same for every variant: they differ only in SLAM.

The registry :data:`VARIANTS` maps each name to one class, which declares the landmark charts
it supports (``charts``) and its per-frame rule (``frame_policy``); adding an estimator is its
module and one line here. The command line's choices are derived from it.
"""

from __future__ import annotations

from enum import Enum

from visslam.core.stereo import ObservationJacobians
from visslam.errors import ConfigError
from visslam.filter.charts import DEFAULT_CHART
from visslam.filter.names import renamed_variant_hint
from visslam.filter.variants.base import SlamVariant
from visslam.filter.variants.ekf import StandardEKF
from visslam.filter.variants.fej import FirstEstimateEKF
from visslam.filter.variants.inekf import InvariantEKF
from visslam.filter.msckf.variant import MultiStateEKF

VARIANTS: dict[str, type[SlamVariant]] = {"ekf": StandardEKF, "fej": FirstEstimateEKF, "inekf": InvariantEKF,
                                          "msckf": MultiStateEKF}
DEFAULT_VARIANT = "inekf"
# The variant names as an enum (its values are the registry's names, the CLI's choices).
VariantName = Enum("VariantName", {name.upper(): name for name in VARIANTS}, type=str)


def check_name(name: object) -> str:
    """``name`` if it names a variant, else :class:`ConfigError` (a one-line hint for a renamed one)."""
    hint = renamed_variant_hint(name)
    if hint is not None:
        raise ConfigError(hint)
    if not isinstance(name, str) or name not in VARIANTS:
        raise ConfigError(f"filter variant must be one of {', '.join(VARIANTS)}, got {name!r}")
    return name


def get_variant(name: str, chart: str = DEFAULT_CHART, jacobians: ObservationJacobians | None = None) -> SlamVariant:
    """A new variant component by name ("ekf", "fej", "inekf", "msckf") with a landmark chart by name
    (one of the variant's ``charts``, see :mod:`visslam.filter.charts`) and, optionally, another
    stereo measurement function (``jacobians``, see :class:`visslam.filter.charts.cartesian.CartesianChart`)."""
    cls = VARIANTS[check_name(name)]
    if chart not in cls.charts:
        raise ConfigError(f"filter {name} supports the landmark charts {', '.join(cls.charts)}, got {chart!r}")
    return cls(chart, jacobians)


__all__ = ["VARIANTS", "DEFAULT_VARIANT", "VariantName", "SlamVariant", "check_name", "get_variant"]
