"""The joint SLAM state: pose + active landmarks, with marginalization of ended tracks.

Marginalizing a Gaussian is dropping its rows and columns, and a landmark that is never
observed again cannot influence the pose, so the poses are exactly those of a filter that
keeps every landmark forever; only the active set costs anything per frame.

What the covariance ``P`` means (which error it is the covariance of) is the filter
variant's business (:mod:`visslam.filter.variants`); the state only stores it, laid out as
:class:`visslam.filter.layout.Layout` says. Data a variant or chart keeps per landmark (a
chart's anchors, first estimates) or beside the pose (a linearization point) rides along in
two mappings the state carries without knowing their meaning.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from visslam.filter.layout import Layout
from visslam.filter.submatrix import take_rows_cols


@dataclass(frozen=True)
class JointState:
    """Mean and covariance of ``[pose; m_1; ...; m_A]``.

    Attributes
    ----------
    world_T_imu : (4, 4) pose mean ``mu``
    ids : (A,) int64 landmark columns of the active landmarks, in state order
    m_world : (A, 3) their means, in the landmark chart's coordinates (world points for the
        Cartesian chart; see :mod:`visslam.filter.charts`)
    P : (n, n) joint covariance of the variant's error, laid out as :attr:`layout`
    landmark_data : name -> (A, ...) per-landmark data in state order, kept and dropped with
        the landmarks (e.g. the chart's ``"anchors"`` (A, 4, 4), ``fej``'s ``"m_lin"`` (A, 3))
    pose_data : name -> array, data beside the pose that a variant owns (e.g. ``fej``'s
        linearization pose ``"world_T_imu_lin"`` (4, 4))

    clones : (C, 4, 4) or None, the poses of a sliding window (the layout's clone block, between
        the pose and the landmarks; an MSCKF-type estimator's; None: no window)

    Like the arrays, the two mappings are never modified once a state holds them (every
    operation builds new ones), so states may share them.
    """

    world_T_imu: NDArray[np.float64]
    ids: NDArray[np.int64]
    m_world: NDArray[np.float64]
    P: NDArray[np.float64]
    landmark_data: Mapping[str, NDArray] = field(default_factory=dict)
    pose_data: Mapping[str, NDArray] = field(default_factory=dict)
    clones: NDArray[np.float64] | None = None

    @classmethod
    def initial(cls, world_T_imu: NDArray[np.float64], P_pose: NDArray[np.float64]) -> JointState:
        """A state with no landmarks: pose (4, 4) and its covariance (6, 6), both copied."""
        return cls(np.array(world_T_imu, dtype=float), np.zeros(0, np.int64), np.zeros((0, 3)), np.array(P_pose, float))

    @property
    def n_active(self) -> int:
        return int(self.ids.shape[0])

    @cached_property
    def layout(self) -> Layout:
        return Layout.of(self.n_active, 0 if self.clones is None else int(self.clones.shape[0]))

    @property
    def anchors(self) -> NDArray[np.float64] | None:
        """(A, 4, 4) the landmark chart's constant frames, or None for a chart without."""
        return self.landmark_data.get("anchors")

    def landmark_blocks(self) -> NDArray[np.float64]:
        """(A, 3, 3) diagonal landmark blocks of ``P``."""
        return self.layout.landmarks.diagonal_blocks(self.P)

    def with_mean(self, world_T_imu: NDArray, m_world: NDArray, P: NDArray) -> JointState:
        """The same landmarks with a new mean and covariance (landmark and pose data kept)."""
        return JointState(world_T_imu, self.ids, m_world, P, self.landmark_data, self.pose_data, self.clones)

    def keep(self, mask: NDArray[np.bool_]) -> JointState:
        """Marginalize out the active landmarks where ``mask`` is False (drop rows and columns)."""
        if np.all(mask):
            return self
        slots = np.flatnonzero(mask)
        _, idx = self.layout.keep_landmarks(slots)
        return JointState(self.world_T_imu, self.ids[slots], self.m_world[slots], take_rows_cols(self.P, idx),
                          {k: v[slots] for k, v in self.landmark_data.items()}, self.pose_data, self.clones)

    def append(self, ids: NDArray[np.int64], m_world: NDArray[np.float64], P: NDArray[np.float64],
               landmark_data: Mapping[str, NDArray] | None = None) -> JointState:
        """Add new landmarks at the end; ``P`` is the already augmented covariance and
        ``landmark_data`` (name -> (L, ...)) their data: the same names as the state's (any
        names when the state has no landmarks yet)."""
        new = dict(landmark_data or {})
        if self.n_active and set(new) != set(self.landmark_data):
            raise ValueError(f"new landmarks carry {sorted(new)}, the state's carry {sorted(self.landmark_data)}")
        data = {k: v if self.n_active == 0 else np.concatenate([self.landmark_data[k], v]) for k, v in new.items()}
        return JointState(self.world_T_imu, np.concatenate([self.ids, ids]), np.concatenate([self.m_world, m_world]),
                          P, data, self.pose_data, self.clones)

    def add_clone(self) -> JointState:
        """Clone the current pose into the window (stochastic cloning, Roumeliotis and Burdick
        2002): the new clone, last in the clone block, has the pose's mean, and its error is the
        pose error, so its rows of ``P`` copy the pose's (its covariance, its cross-covariance with
        the pose, the other clones and the landmarks)."""
        _, idx = self.layout.with_clone()
        clones = self.world_T_imu[None].copy() if self.clones is None else np.concatenate([self.clones, self.world_T_imu[None]])
        return JointState(self.world_T_imu, self.ids, self.m_world, self.P[np.ix_(idx, idx)], self.landmark_data,
                          self.pose_data, clones)

    def keep_clones(self, mask: NDArray[np.bool_]) -> JointState:
        """Marginalize the clones where ``mask`` (C,) is False (drop their rows and columns)."""
        if self.clones is None or np.all(mask):
            return self
        items = np.flatnonzero(mask)
        _, idx = self.layout.keep_clones(items)
        return JointState(self.world_T_imu, self.ids, self.m_world, self.P[np.ix_(idx, idx)], self.landmark_data,
                          self.pose_data, self.clones[items])

    def drop_oldest_clones(self, window: int) -> JointState:
        """Marginalize the oldest clones beyond ``window`` (keep the newest ``window``)."""
        n = 0 if self.clones is None else self.clones.shape[0]
        return self if n <= window else self.keep_clones(np.arange(n) >= n - window)
