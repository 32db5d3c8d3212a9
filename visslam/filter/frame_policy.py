"""Frame policies: the per-frame rule of an estimator, one class per kind of estimator.

After the prediction to frame k, an estimator decides what to do with the frame's
observations. The rule belongs to the estimator, not to the loop:

- :class:`EkfSlamFrame` (``ekf``, ``fej``, ``inekf``): marginalize the landmarks whose track
  ended (the data says when: a column's last observed frame), update with the observations of
  the landmarks in the state (one batched, gated update), let the track policy split columns
  whose observations keep failing the gate, then initialize the newly seen landmarks from the
  updated pose. The observation that initializes a landmark is not used as an update.
- a sliding-window (MSCKF) policy would instead clone the pose into the layout's clone block,
  update with the tracks that ended (their landmark projected out) and marginalize the oldest
  clone; it uses the same :class:`FrameContext` and lives in its estimator's module.

A policy works through a :class:`FrameContext` (:class:`visslam.filter.slam.SlamFilter`): the
state and variant, the frame's observations, and the bookkeeping of landmark ids, the map and
the counters, so that it never touches the filter's arrays.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from visslam.filter.update import UpdateOutcome, usable


class FrameContext(Protocol):
    """What a frame policy may use of the filter it runs in (see :class:`visslam.filter.slam.SlamFilter`)."""

    state: object  # JointState
    variant: object  # SlamVariant
    cfg: object  # FilterConfig
    ds: object  # Dataset
    counts: object  # FrameCounts

    def observations(self, k: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]: ...
    def ended(self, k: int) -> NDArray[np.bool_]: ...
    def marginalize(self, ended: NDArray[np.bool_]) -> None: ...
    def slots(self, columns: NDArray[np.int64]) -> NDArray[np.int64]: ...
    def ids(self, columns: NDArray[np.int64]) -> NDArray[np.int64]: ...
    def started(self, ids: NDArray[np.int64]) -> NDArray[np.bool_]: ...
    def update(self, k: int, columns: NDArray[np.int64], slots: NDArray[np.int64], z: NDArray[np.float64]) -> UpdateOutcome: ...
    def split(self, k: int, columns: NDArray[np.int64], accepted: NDArray[np.bool_]) -> bool: ...
    def initialize(self, k: int, columns: NDArray[np.int64], z: NDArray[np.float64]) -> None: ...


class FramePolicy(ABC):
    """The per-frame rule of an estimator, run after the prediction to frame k."""

    name: str = ""

    @abstractmethod
    def process(self, flt: FrameContext, k: int) -> None:
        """Use frame k's observations: change ``flt.state`` through the context's operations."""


class EkfSlamFrame(FramePolicy):
    """EKF-SLAM: marginalize ended tracks, update with the landmarks in the state, split, initialize."""

    name = "ekf_slam"

    def process(self, flt: FrameContext, k: int) -> None:
        cfg = flt.cfg
        ended = flt.ended(k)
        if np.any(ended):
            flt.marginalize(ended)

        lm, z = flt.observations(k)
        ok = usable(z, cfg.min_disparity_px)
        slot = flt.slots(lm)
        upd = np.flatnonzero(ok & (slot >= 0))
        front = (flt.variant.in_front(flt.ds.camera, flt.state, slot[upd], cfg.min_depth_m) if upd.size
                 else np.zeros(0, bool))
        upd = upd[front]
        flt.counts.n_skipped[k] = int(np.count_nonzero(~ok) + np.count_nonzero(~front))

        if upd.size:
            out = flt.update(k, lm[upd], slot[upd], z[upd])
            if flt.split(k, lm[upd], out.accepted):
                slot = flt.slots(lm)  # the split columns are out of the state now

        known = flt.started(flt.ids(lm))
        # seen again after its track was marginalized: impossible with the last-frame rule, but counted
        flt.counts.n_skipped[k] += int(np.count_nonzero(ok & (slot < 0) & known))
        new = np.flatnonzero(ok & (slot < 0) & ~known)
        if new.size:
            flt.initialize(k, lm[new], z[new])
