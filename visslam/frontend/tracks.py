"""Track bookkeeping: which tracks are alive, their columns, and the course's features layout.

A track gets a new column when it is detected and keeps it while it is followed frame after
frame; once lost it is never resumed. Columns are numbered in the order tracks start, so
every column is one contiguous run of frames and columns are sorted by their first frame,
as the course format requires (``Observations.from_arrays`` then gives the dense layout).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from visslam.io.dataset import Observations


@dataclass(frozen=True)
class TrackState:
    """The tracks alive after a frame.

    Attributes
    ----------
    column : (T,) int64 feature column of each track
    left : (T, 2) float32 ``(uL, vL)`` in the frame's left image
    right : (T, 2) float32 ``(uR, vR)`` in its right image
    next_column : the column the next new track gets
    flow : (T, 2) float32 the left point's motion into this frame (0 for a new track): the
        guess for the next frame, as image motion changes slowly from frame to frame
    """

    column: NDArray[np.int64]
    left: NDArray[np.float32]
    right: NDArray[np.float32]
    next_column: int = 0
    flow: NDArray[np.float32] | None = None

    @classmethod
    def empty(cls) -> TrackState:
        return cls(np.zeros(0, np.int64), np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float32), 0,
                   np.zeros((0, 2), np.float32))

    @property
    def predicted(self) -> NDArray[np.float32]:
        """(T, 2) where the left points are expected in the next frame (constant image motion)."""
        return self.left if self.flow is None else (self.left + self.flow).astype(np.float32)

    def __len__(self) -> int:
        return int(self.column.shape[0])

    @property
    def disparity_px(self) -> NDArray[np.float32]:
        """(T,) ``uL - uR``."""
        return self.left[:, 0] - self.right[:, 0]


def advance(state: TrackState, keep: NDArray[np.bool_], left: NDArray[np.float32], right: NDArray[np.float32],
            new_left: NDArray[np.float32], new_right: NDArray[np.float32]) -> TrackState:
    """The state of the next frame: the kept tracks at their new positions, then new tracks.

    Parameters
    ----------
    state : the previous frame's tracks (T)
    keep : (T,) bool, tracks followed into this frame
    left, right : (T, 2) float32 their positions in this frame (rows of dropped tracks ignored)
    new_left, new_right : (Q, 2) float32 tracks detected in this frame, in column order
    """
    Q = new_left.shape[0]
    column = np.concatenate([state.column[keep], state.next_column + np.arange(Q, dtype=np.int64)])
    flow = np.concatenate([left[keep] - state.left[keep], np.zeros((Q, 2), np.float32)])
    return TrackState(column=column,
                      left=np.concatenate([left[keep], new_left]).astype(np.float32),
                      right=np.concatenate([right[keep], new_right]).astype(np.float32),
                      next_column=state.next_column + Q, flow=flow.astype(np.float32))


@dataclass(frozen=True)
class FrameObservations:
    """The observations of one frame: (L,) columns and (L, 4) ``[uL, vL, uR, vR]``."""

    frame: int
    column: NDArray[np.int64]
    z_px: NDArray[np.float64]


def frame_observations(frame: int, state: TrackState) -> FrameObservations:
    """What ``state`` (the tracks alive after ``frame``) observes in ``frame``."""
    z = np.concatenate([state.left, state.right], axis=1).astype(np.float64)
    return FrameObservations(frame, state.column.copy(), z)


def to_observations(frames: Sequence[FrameObservations], n_frames: int, n_columns: int) -> Observations:
    """Sparse observations of ``n_frames`` frames (frame numbers 0-based, relative to the output)."""
    if frames:
        frame = np.concatenate([np.full(f.column.shape[0], f.frame, np.int64) for f in frames])
        column = np.concatenate([f.column for f in frames])
        z = np.concatenate([f.z_px for f in frames]).reshape(-1, 4)
    else:
        frame = column = np.zeros(0, np.int64)
        z = np.zeros((0, 4))
    return Observations.from_arrays(frame, column, z, n_frames, n_columns)


def drop_short(obs: Observations, min_length: int) -> Observations:
    """``obs`` without the columns observed in fewer than ``min_length`` frames, the others
    renumbered in their order (so still sorted by first frame)."""
    length = obs.track_lengths()
    kept = length >= min_length
    new_column = np.cumsum(kept) - 1
    rows = kept[obs.landmark]
    return Observations.from_arrays(obs.frame[rows], new_column[obs.landmark[rows]], obs.z_px[rows], obs.n_frames,
                                    int(kept.sum()))


def check_columns(obs: Observations) -> None:
    """Raise ValueError unless every column is one contiguous run and columns are sorted by first frame
    (the course layout; a programming error here, never bad input)."""
    M = obs.n_landmarks
    if M == 0:
        return
    first = np.full(M, np.iinfo(np.int64).max)
    last = np.full(M, -1)
    np.minimum.at(first, obs.landmark, obs.frame)
    np.maximum.at(last, obs.landmark, obs.frame)
    count = obs.track_lengths()
    if np.any(count == 0):
        raise ValueError(f"column {int(np.flatnonzero(count == 0)[0])} has no observation")
    if np.any(last - first + 1 != count):
        raise ValueError(f"column {int(np.flatnonzero(last - first + 1 != count)[0])} is not one contiguous run")
    if np.any(np.diff(first) < 0):
        raise ValueError("columns are not sorted by their first frame")
