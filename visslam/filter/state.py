"""The joint SLAM state: pose + active landmarks, with marginalization of ended tracks.

Marginalizing a Gaussian is dropping its rows and columns, and a landmark that is never
observed again cannot influence the pose, so the poses are exactly those of a filter that
keeps every landmark forever; only the active set costs anything per frame.

What the covariance ``P`` means (which error it is the covariance of) is the filter
variant's business (:mod:`visslam.filter.variants`); the state only stores it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class JointState:
    """Mean and covariance of ``[pose; m_1; ...; m_A]``.

    Attributes
    ----------
    world_T_imu : (4, 4) pose mean ``mu``
    ids : (A,) int64 landmark columns of the active landmarks, in state order
    m_world : (A, 3) their means, in the landmark chart's coordinates (world points for the
        Cartesian chart; see :mod:`visslam.filter.charts`)
    P : (6 + 3A, 6 + 3A) joint covariance of the variant's error, pose block first
    world_T_imu_lin : (4, 4) or None, the pose a variant linearizes at when that is not the
        mean (first-estimate Jacobians)
    m_lin : (A, 3) or None, the landmarks' first estimates (``fej``'s linearization points)
    anchors : (A, 4, 4) or None, the chart's constant per-landmark frames
    """

    world_T_imu: NDArray[np.float64]
    ids: NDArray[np.int64]
    m_world: NDArray[np.float64]
    P: NDArray[np.float64]
    world_T_imu_lin: NDArray[np.float64] | None = None
    m_lin: NDArray[np.float64] | None = None
    anchors: NDArray[np.float64] | None = None

    @classmethod
    def initial(cls, world_T_imu: NDArray[np.float64], P_pose: NDArray[np.float64]) -> JointState:
        """A state with no landmarks: pose (4, 4) and its covariance (6, 6), both copied."""
        return cls(np.array(world_T_imu, dtype=float), np.zeros(0, np.int64), np.zeros((0, 3)), np.array(P_pose, float))

    @property
    def n_active(self) -> int:
        return int(self.ids.shape[0])

    def landmark_blocks(self) -> NDArray[np.float64]:
        """(A, 3, 3) diagonal landmark blocks of ``P``."""
        idx = np.arange(self.n_active)
        return self.P[6:, 6:].reshape(self.n_active, 3, self.n_active, 3)[idx, :, idx, :]

    def with_mean(self, world_T_imu: NDArray, m_world: NDArray, P: NDArray) -> JointState:
        """The same landmarks with a new mean and covariance (linearization points kept)."""
        return JointState(world_T_imu, self.ids, m_world, P, self.world_T_imu_lin, self.m_lin, self.anchors)

    def keep(self, mask: NDArray[np.bool_]) -> JointState:
        """Marginalize out the active landmarks where ``mask`` is False (drop rows and columns)."""
        if np.all(mask):
            return self
        slots = np.flatnonzero(mask)
        idx = np.concatenate([np.arange(6), (6 + 3 * slots[:, None] + np.arange(3)).ravel()])
        return JointState(self.world_T_imu, self.ids[slots], self.m_world[slots], self.P[np.ix_(idx, idx)],
                          self.world_T_imu_lin, None if self.m_lin is None else self.m_lin[slots],
                          None if self.anchors is None else self.anchors[slots])

    def append(self, ids: NDArray[np.int64], m_world: NDArray[np.float64], P: NDArray[np.float64],
               m_lin: NDArray[np.float64] | None = None, anchors: NDArray[np.float64] | None = None) -> JointState:
        """Add new landmarks at the end; ``P`` is the already augmented covariance."""
        lin = None
        if self.m_lin is not None or m_lin is not None:
            new = m_world if m_lin is None else m_lin
            old = self.m_world if self.m_lin is None else self.m_lin
            lin = new if self.n_active == 0 else np.concatenate([old, new])
        anc = None
        if anchors is not None:
            anc = anchors if self.anchors is None or self.n_active == 0 else np.concatenate([self.anchors, anchors])
        elif self.anchors is not None:
            raise ValueError("landmarks of an anchored chart need anchors")
        return JointState(self.world_T_imu, np.concatenate([self.ids, ids]), np.concatenate([self.m_world, m_world]),
                          P, self.world_T_imu_lin, lin, anc)
