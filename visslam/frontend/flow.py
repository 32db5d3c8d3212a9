"""Pyramidal Lucas-Kanade (OpenCV) on point arrays, with a forward-backward check.

Points are ``(P, 2)`` float32 pixel positions ``(u, v)``: ``u`` the column, ``v`` the row,
the centre of pixel column ``i`` at ``u = i`` (OpenCV's convention and the course's).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from visslam.frontend.params import FlowParams


def lucas_kanade(prev: NDArray[np.uint8], nxt: NDArray[np.uint8], pts: NDArray[np.float32],
                 guess: NDArray[np.float32] | None, params: FlowParams) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Track ``pts`` of ``prev`` into ``nxt``.

    Parameters
    ----------
    prev, nxt : (H, W) uint8 images
    pts : (P, 2) float32 points in ``prev``
    guess : (P, 2) float32 initial positions in ``nxt`` (None: the same positions)
    params : FlowParams

    Returns
    -------
    new : (P, 2) float32 positions in ``nxt``
    ok : (P,) bool, converged and inside ``nxt``
    """
    P = pts.shape[0]
    if P == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    p0 = np.ascontiguousarray(pts, dtype=np.float32).reshape(-1, 1, 2)
    p1 = np.ascontiguousarray(pts if guess is None else guess, dtype=np.float32).reshape(-1, 1, 2).copy()
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, params.iterations, params.epsilon_px)
    new, status, _ = cv2.calcOpticalFlowPyrLK(
        prev, nxt, p0, p1, winSize=(params.window_px, params.window_px), maxLevel=params.levels,
        criteria=criteria, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, minEigThreshold=params.min_eigen)
    new = new.reshape(-1, 2)
    H, W = nxt.shape[:2]
    ok = (status.reshape(-1) == 1) & np.all(np.isfinite(new), axis=1)
    ok &= (new[:, 0] >= 0) & (new[:, 0] <= W - 1) & (new[:, 1] >= 0) & (new[:, 1] <= H - 1)
    return new, ok


def forward_backward(prev: NDArray[np.uint8], nxt: NDArray[np.uint8], pts: NDArray[np.float32],
                     guess: NDArray[np.float32] | None, params: FlowParams,
                     threshold_px: float) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32]]:
    """Track forward, then back from the result; keep points that return within ``threshold_px``.

    Returns
    -------
    new : (P, 2) float32 positions in ``nxt``
    ok : (P,) bool, both directions converged and the round trip is within ``threshold_px``
    error : (P,) float32 round-trip distance (px; inf where a direction failed)
    """
    new, ok = lucas_kanade(prev, nxt, pts, guess, params)
    back, ok_back = lucas_kanade(nxt, prev, new, pts, params)
    error = np.where(ok & ok_back, np.linalg.norm(back - pts, axis=1), np.inf).astype(np.float32)
    return new, ok & ok_back & (error <= threshold_px), error
