"""The right-image match of left points in a rectified pair.

Lucas-Kanade from left to right, starting on the same row (at a disparity guess), then the
checks of a rectified rig: the row moved by at most ``max_row_diff_px`` (the course data has
``|vL - vR| <= 1`` px), the disparity ``uL - uR`` is positive, and tracking back from right to
left returns within ``back_threshold_px`` of the left point (rejects matches on repeated
texture and at occlusions, where only one direction converges to the same place).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.frontend.flow import forward_backward
from visslam.frontend.params import StereoParams


def match_right(left: NDArray[np.uint8], right: NDArray[np.uint8], pts_left: NDArray[np.float32],
                disparity_guess_px: NDArray[np.float32] | None,
                params: StereoParams) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Find ``pts_left`` in the right image.

    Parameters
    ----------
    left, right : (H, W) uint8 rectified images of one frame
    pts_left : (P, 2) float32 left points
    disparity_guess_px : (P,) float32 where to start (``uR = uL - guess``, same row); None: 0
    params : StereoParams

    Returns
    -------
    pts_right : (P, 2) float32 ``(uR, vR)``
    ok : (P,) bool, every check passed
    """
    guess = pts_left.copy()
    if disparity_guess_px is not None:
        guess[:, 0] -= disparity_guess_px
    pts_right, ok, _ = forward_backward(left, right, pts_left, guess, params.flow, params.back_threshold_px)
    ok &= np.abs(pts_right[:, 1] - pts_left[:, 1]) <= params.max_row_diff_px
    ok &= (pts_left[:, 0] - pts_right[:, 0]) > params.min_disparity_px
    return pts_right, ok
