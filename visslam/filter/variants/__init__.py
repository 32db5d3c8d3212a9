"""SLAM filter variants: one interface, chosen by name (``--filter``, ``[filter] variant``).

==========  ===============================================================================
``ekf``     the standard EKF of the course: right-perturbation pose error, Jacobians at the
            current estimates (:mod:`.ekf`)
``fej``     the same chart with first-estimate Jacobians: every Jacobian of a landmark at its
            first estimate, propagation at the predicted (pre-update) poses (:mod:`.fej`)
``iekf``    the right-invariant EKF on SE_{1+K}(3): error ``eta = X X_hat^-1`` over the pose and
            the active landmarks (:mod:`.iekf`)
==========  ===============================================================================

Every variant reports covariances in the harness's convention (pose: ``T_true = mu exp(xi^)``;
landmarks: ``m_true = m + e``), so NEES, plots and Monte Carlo treat them alike. Predict and
mapping modes are the same for every variant: they differ only in SLAM.
"""

from __future__ import annotations

from visslam.core.stereo import ObservationJacobians
from visslam.errors import ConfigError
from visslam.filter.charts import DEFAULT_CHART
from visslam.filter.variants.base import SlamVariant
from visslam.filter.variants.ekf import StandardEKF
from visslam.filter.variants.fej import FirstEstimateEKF
from visslam.filter.variants.iekf import RightInvariantEKF
from visslam.filter.variants.invariant_pose import InvariantPoseEKF

VARIANTS: dict[str, type[SlamVariant]] = {"ekf": StandardEKF, "fej": FirstEstimateEKF, "iekf": RightInvariantEKF}
DEFAULT_VARIANT = "iekf"


def get_variant(name: str, chart: str = DEFAULT_CHART, jacobians: ObservationJacobians | None = None) -> SlamVariant:
    """A new variant component by name ("ekf", "fej", "iekf") with a landmark chart by name
    (see :mod:`visslam.filter.charts`) and, optionally, another stereo measurement function
    (``jacobians``, see :class:`visslam.filter.charts.cartesian.CartesianChart`)."""
    try:
        cls = VARIANTS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"filter must be one of {', '.join(VARIANTS)}, got {name!r}") from None
    if name == "iekf" and chart != "cartesian":
        return InvariantPoseEKF(chart, jacobians)
    return cls(chart, jacobians)


__all__ = ["VARIANTS", "DEFAULT_VARIANT", "SlamVariant", "get_variant"]
