"""The interface of a landmark chart (see :mod:`visslam.filter.charts`)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from visslam.core.stereo import StereoCamera


class LandmarkChart(ABC):
    """Coordinates of L landmarks, ``theta`` (L, 3), with optional per-landmark ``anchors``
    (L, 4, 4) (constants fixed at initialization; None when the chart has none)."""

    name: str = ""

    @abstractmethod
    def anchors_for(self, camera: StereoCamera, world_T_imu: NDArray, n: int) -> NDArray | None:
        """The anchors (n, 4, 4) of n landmarks initialized from pose ``world_T_imu`` (or None)."""

    @abstractmethod
    def initialize(
        self, camera: StereoCamera, world_T_imu: NDArray, z: NDArray, min_disparity_px: float, anchors: NDArray | None
    ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        """Coordinates of L landmarks observed as z (L, 4) from ``world_T_imu``.

        Returns
        -------
        theta : (L, 3), G_pose : (L, 3, 6) ``dtheta/dxi`` for ``world_T_imu exp(xi^)``,
        G_z : (L, 3, 4) ``dtheta/dz``, valid : (L,) bool
        """

    @abstractmethod
    def observation(
        self, camera: StereoCamera, world_T_imu: NDArray, theta: NDArray, anchors: NDArray | None
    ) -> tuple[NDArray, NDArray, NDArray]:
        """z_hat (L, 4), H_pose (L, 4, 6) (right perturbation), H_theta (L, 4, 3)."""

    def landmark_observation(
        self, camera: StereoCamera, world_T_imu: NDArray, theta: NDArray, anchors: NDArray | None
    ) -> tuple[NDArray, NDArray]:
        """z_hat (L, 4) and H_theta (L, 4, 3) of :meth:`observation` without the pose Jacobian
        (for an error whose observation does not depend on the pose error); a chart that can
        skip computing it overrides this."""
        z_hat, _, H_theta = self.observation(camera, world_T_imu, theta, anchors)
        return z_hat, H_theta

    @abstractmethod
    def in_front(self, camera: StereoCamera, world_T_imu: NDArray, theta: NDArray, anchors: NDArray | None,
                 min_depth_m: float) -> NDArray[np.bool_]:
        """(L,) landmarks whose predicted depth in the left camera exceeds ``min_depth_m``."""

    @abstractmethod
    def points(self, theta: NDArray, anchors: NDArray | None) -> NDArray:
        """(L, 3) world points (NaN where the coordinates name no finite point)."""

    @abstractmethod
    def point_jacobian(self, theta: NDArray, anchors: NDArray | None) -> NDArray:
        """(L, 3, 3) ``dm/dtheta`` (NaN where no finite point)."""

    @abstractmethod
    def motion_jacobian(self, theta: NDArray, anchors: NDArray | None) -> NDArray:
        """(L, 3, 6) change of the coordinates when the world point moves by a rigid motion
        ``v = [t; phi]`` (``m -> m + t + phi x m``), at ``theta``."""

    @abstractmethod
    def transform(self, theta: NDArray, anchors: NDArray | None, G: NDArray) -> NDArray:
        """(L, 3) coordinates of the points moved by the rigid transform ``G`` (4, 4)."""

    @abstractmethod
    def coordinates(self, m_world: NDArray, anchors: NDArray | None) -> NDArray:
        """(L, 3) coordinates of world points (L, 3) in this chart (inverse of :meth:`points`)."""
