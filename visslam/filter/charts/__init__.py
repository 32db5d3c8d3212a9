"""Landmark charts: how a landmark's 3 state coordinates map to a world point.

==================  ======================================================================
``cartesian``       the world point itself, ``m = theta`` (:mod:`.cartesian`)
``inverse_depth``   anchored inverse depth ``theta = (a, b, rho)`` in the left camera frame
                    that first saw the landmark (Civera, Davison and Montiel 2008):
                    ``m = A [a, b, 1] / rho`` (:mod:`.inverse_depth`)
==================  ======================================================================

A chart initializes a landmark from a stereo observation (with the Jacobians of its
coordinates w.r.t. the body-frame pose error and the pixels), predicts observations with
Jacobians, tells whether a landmark is in front of the camera, and converts its coordinates
(and covariance, by :meth:`point_jacobian`) to world points for the harness. The body-chart
variants (``ekf``, ``fej``) take any chart; ``inekf`` takes either, with a right-invariant
error of its own for each (its Cartesian landmarks are elements of the group SE_{1+K}(3)).
Each variant declares the charts it supports (``SlamVariant.charts``).
"""

from __future__ import annotations

from visslam.core.stereo import ObservationJacobians
from visslam.errors import ConfigError
from visslam.filter.charts.base import LandmarkChart
from visslam.filter.charts.cartesian import CartesianChart
from visslam.filter.charts.inverse_depth import InverseDepthChart

CHARTS: dict[str, type[LandmarkChart]] = {"cartesian": CartesianChart, "inverse_depth": InverseDepthChart}
DEFAULT_CHART = "inverse_depth"


def get_chart(name: str, jacobians: ObservationJacobians | None = None) -> LandmarkChart:
    """A landmark chart component by name ("cartesian", "inverse_depth"); ``jacobians`` replaces
    the stereo measurement function of a chart that predicts world points (Cartesian)."""
    try:
        cls = CHARTS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"landmark chart must be one of {', '.join(CHARTS)}, got {name!r}") from None
    if jacobians is None:
        return cls()
    if cls is not CartesianChart:
        raise ConfigError(f"the {name} chart predicts homogeneous points: observation_jacobians applies to the "
                          "cartesian chart only")
    return cls(jacobians)


__all__ = ["CHARTS", "DEFAULT_CHART", "LandmarkChart", "get_chart"]
