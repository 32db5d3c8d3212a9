"""Where each block of the joint error state lives: the state ``Layout`` of typed blocks.

The error state of every estimator here is a stack of typed blocks (the idea of OpenVINS'
``Type``), each with a start column and a size::

    [ pose (6) | clones (6 per clone) | landmarks (3 per landmark) ]

- ``pose``: the current IMU pose error, always first (columns 0..5), in the variant's chart;
- ``clones``: a sliding window of past pose errors (MSCKF-type estimators; none today);
- ``landmarks``: the active landmarks, appended at the end when initialized (state
  augmentation) and dropped when their track ends (marginalization), so the block that
  changes most often is the last.

Code that indexes the covariance asks the layout for columns; no module spells out
``6 + 3 * slot``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray

POSE_DIM = 6  # [rho or v; phi]: translation then rotation, twist order
CLONE_DIM = 6
LANDMARK_DIM = 3
POSE = slice(0, POSE_DIM)  # the pose block's columns in every layout


class BlockKind(Enum):
    """The kinds of state blocks."""

    POSE = "pose"
    CLONES = "clones"
    LANDMARKS = "landmarks"


@dataclass(frozen=True)
class Block:
    """A block of ``count`` items of ``dim`` columns each, starting at column ``start``."""

    kind: BlockKind
    start: int
    count: int
    dim: int
    size: int = field(init=False, compare=False)  # count * dim
    stop: int = field(init=False, compare=False)  # start + size
    slice: slice = field(init=False, compare=False)  # its columns, start:stop

    def __post_init__(self) -> None:  # computed once: the filter asks for them every frame
        object.__setattr__(self, "size", self.count * self.dim)
        object.__setattr__(self, "stop", self.start + self.size)
        object.__setattr__(self, "slice", slice(self.start, self.stop))

    def columns(self, items: NDArray[np.int64]) -> NDArray[np.int64]:
        """(L, dim) state columns of the items (L,) (positions within the block)."""
        return self.start + self.dim * np.asarray(items, dtype=np.int64)[:, None] + np.arange(self.dim)

    def diagonal_blocks(self, P: NDArray[np.float64]) -> NDArray[np.float64]:
        """(count, dim, dim) the items' own blocks of ``P`` (views of a copy)."""
        idx = np.arange(self.count)
        return P[self.slice, self.slice].reshape(self.count, self.dim, self.count, self.dim)[idx, :, idx, :]

    def cross(self, P: NDArray[np.float64], other: Block) -> NDArray[np.float64]:
        """(count, other.size, dim) each item's columns against the block ``other``:
        ``P[other, item]`` per item."""
        return P[other.slice, self.slice].reshape(other.size, self.count, self.dim).transpose(1, 0, 2)


@dataclass(frozen=True)
class Layout:
    """The blocks of a joint error state ``[pose | clones | landmarks]``.

    Attributes
    ----------
    n_landmarks : A, active landmarks (3 columns each)
    n_clones : C, pose clones of a sliding window (6 columns each)
    """

    n_landmarks: int
    n_clones: int = 0

    @staticmethod
    @lru_cache(maxsize=4096)
    def of(n_landmarks: int, n_clones: int = 0) -> Layout:
        """The layout with these counts; one shared instance per counts (layouts are immutable,
        and the filter asks for one per state, several times a frame)."""
        return Layout(n_landmarks, n_clones)

    @classmethod
    def filling(cls, n: int) -> Layout:
        """The layout of pose and landmarks (no clones) of an (n, n) covariance."""
        n_landmarks, rest = divmod(n - POSE_DIM, LANDMARK_DIM)
        if rest or n_landmarks < 0:
            raise ValueError(f"a {n}-dimensional state is not a pose and landmarks")
        return cls.of(n_landmarks)

    @cached_property
    def pose(self) -> Block:
        return Block(BlockKind.POSE, 0, 1, POSE_DIM)

    @cached_property
    def clones(self) -> Block:
        return Block(BlockKind.CLONES, POSE_DIM, self.n_clones, CLONE_DIM)

    @cached_property
    def landmarks(self) -> Block:
        return Block(BlockKind.LANDMARKS, self.clones.stop, self.n_landmarks, LANDMARK_DIM)

    @cached_property
    def size(self) -> int:
        """n, the dimension of the error state."""
        return self.landmarks.stop

    def landmark_columns(self, slots: NDArray[np.int64]) -> NDArray[np.int64]:
        """(L, 3) columns of the landmarks at ``slots`` (positions in the landmark block)."""
        return self.landmarks.columns(slots)

    def keep_landmarks(self, slots: NDArray[np.int64]) -> tuple[Layout, NDArray[np.int64]]:
        """The layout with only the landmarks ``slots`` (in that order) and the state columns
        (n',) to keep: marginalizing the others is dropping their rows and columns."""
        head = np.arange(self.landmarks.start)
        return Layout.of(len(slots), self.n_clones), np.concatenate([head, self.landmark_columns(slots).ravel()])

    def with_clone(self) -> tuple[Layout, NDArray[np.int64]]:
        """The layout with one more clone, at the end of the clone block, and the old state's
        column (n + 6,) each new column copies: the new clone's columns copy the pose's (its
        error is the pose error at cloning, ``x_c = x_pose``), so ``P[np.ix_(idx, idx)]`` is the
        augmented covariance ``J P J'`` with ``J = [I; [I_6 0]]`` rearranged, cross-covariances
        included."""
        idx = np.concatenate([np.arange(self.clones.stop), np.arange(POSE_DIM),
                              np.arange(self.landmarks.start, self.size)])
        return Layout.of(self.n_landmarks, self.n_clones + 1), idx

    def keep_clones(self, items: NDArray[np.int64]) -> tuple[Layout, NDArray[np.int64]]:
        """The layout with only the clones ``items`` (positions in the clone block, in that order)
        and the state columns (n',) to keep: marginalizing the others."""
        items = np.asarray(items, dtype=np.int64)
        idx = np.concatenate([np.arange(POSE_DIM), self.clones.columns(items).ravel(),
                              np.arange(self.landmarks.start, self.size)])
        return Layout.of(self.n_landmarks, int(items.size)), idx

    def with_landmarks(self, n_new: int) -> Layout:
        """The layout after appending ``n_new`` landmarks at the end."""
        return Layout.of(self.n_landmarks + n_new, self.n_clones)
