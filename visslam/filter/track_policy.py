"""What a rejected observation says about its track: the track policy, a filter component.

The course files' landmark columns are not always one physical point. Against the KITTI truth
of ``0027.npz``, 56 % of the columns with four or more observations stray more than 5 px from
the best single point fitted to them, and 95 % of those do so by a jump (a step over 3 px
between consecutive frames): the tracker moved to another feature and kept the column
(``docs/real-data.md``, "Where the real-data error comes from"). A filter that keeps such a
column as one landmark either rejects the rest of the track at its gate or, for a small jump,
accepts observations of a different point.

Policies, chosen by name (``[filter] track_policy``, ``--track-policy``):

- ``keep``: a rejected observation is dropped; the landmark stays (the course's model, and
  right for isolated mismatches);
- ``split``: after ``split_after`` consecutive rejections of a landmark its column is taken to
  have changed feature: the landmark ends there (it is marginalized, as at the end of a track)
  and the last rejected observation initializes a new landmark of the same column.

The policy only decides; :class:`visslam.filter.slam.SlamFilter` does the marginalizing and
initializing, the same steps as for ending and starting tracks.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError

TRACK_POLICIES = ("keep", "split")
DEFAULT_TRACK_POLICY = "split"
DEFAULT_SPLIT_AFTER = 2


def check(name: object, split_after: object) -> None:
    """Raise :class:`ConfigError` unless ``name`` is a policy and ``split_after`` an int >= 1."""
    if not isinstance(name, str) or name not in TRACK_POLICIES:
        raise ConfigError(f"track_policy must be one of {', '.join(TRACK_POLICIES)}, got {name!r}")
    if isinstance(split_after, bool) or not isinstance(split_after, int) or not 1 <= split_after <= 1000:
        raise ConfigError(f"split_after must be an integer in [1, 1000], got {split_after!r}")


class TrackPolicy:
    """Counts consecutive rejections per landmark and says which columns to split.

    Parameters
    ----------
    name : "keep" or "split"
    split_after : consecutive rejections of one landmark that split its column (split only)
    n_ids : size of the landmark id space (ids are the filter's internal landmark ids); see
        :meth:`grow`
    """

    def __init__(self, name: str, split_after: int, n_ids: int) -> None:
        check(name, split_after)
        self.name, self.split_after = name, split_after
        self._streak = np.zeros(n_ids, np.int64)  # consecutive rejections so far, per landmark id
        self.n_split = 0

    def grow(self, n_ids: int) -> None:
        """Extend the id space to ``n_ids`` (new ids have no rejections)."""
        if n_ids > self._streak.shape[0]:
            self._streak = np.concatenate([self._streak, np.zeros(n_ids - self._streak.shape[0], np.int64)])

    def reset(self, ids: NDArray[np.int64]) -> None:
        """Forget the rejections of the landmarks ``ids`` (their column starts again)."""
        self._streak[ids] = 0

    def after_update(self, ids: NDArray[np.int64], accepted: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Record one gated update of the landmarks ``ids`` (L,); returns (L,) True where the
        landmark's column is to start a new landmark (always False for ``keep``)."""
        if self.name == "keep":
            return np.zeros(ids.shape[0], bool)
        self._streak[ids] = np.where(accepted, 0, self._streak[ids] + 1)
        split = self._streak[ids] >= self.split_after
        self.n_split += int(np.count_nonzero(split))
        return split

    def describe(self) -> str:
        """One line for the results' info."""
        if self.name == "keep":
            return "keep (a rejected observation is dropped, its landmark kept)"
        return (f"split after {self.split_after} consecutive rejection(s): "
                f"{self.n_split} landmark(s) ended, their columns re-initialized")
