"""Shi-Tomasi corners (``cv2.goodFeaturesToTrack``) in the image regions no track covers."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from visslam.frontend.params import DetectParams


def free_mask(shape: tuple[int, int], pts: NDArray[np.float32], radius_px: float, border_px: int) -> NDArray[np.uint8]:
    """(H, W) uint8 mask, 255 where a new corner may go: inside the border, outside circles of
    ``radius_px`` around ``pts`` (P, 2)."""
    H, W = shape
    mask = np.zeros((H, W), np.uint8)
    mask[border_px:H - border_px, border_px:W - border_px] = 255
    r = int(np.ceil(radius_px))
    for u, v in np.rint(pts).astype(np.int64):
        cv2.circle(mask, (int(u), int(v)), r, 0, thickness=-1)
    return mask


def candidates(image: NDArray[np.uint8], params: DetectParams) -> NDArray[np.float32]:
    """Shi-Tomasi corners of the whole image (inside the border), strongest first.

    Up to ``candidate_factor * max_features`` of them, so that after the ones near existing
    tracks are dropped (:func:`select`) the empty regions still have enough. Independent of the
    tracks, so it can run while they are being followed into the frame.

    Parameters
    ----------
    image : (H, W) uint8 left image
    params : DetectParams

    Returns
    -------
    (C, 2) float32 corners (integer pixel positions), strongest first (OpenCV's order)
    """
    mask = free_mask(image.shape[:2], np.zeros((0, 2), np.float32), 0.0, params.border_px)
    corners = cv2.goodFeaturesToTrack(image, maxCorners=params.candidate_factor * params.max_features,
                                      qualityLevel=params.quality, minDistance=params.min_distance_px, mask=mask,
                                      blockSize=params.block_size)
    if corners is None:
        return np.zeros((0, 2), np.float32)
    return corners.reshape(-1, 2).astype(np.float32)


def select(corners: NDArray[np.float32], existing: NDArray[np.float32], shape: tuple[int, int],
           params: DetectParams) -> NDArray[np.float32]:
    """The strongest ``corners`` farther than ``min_distance_px`` from every ``existing`` track,
    at most ``max_features - len(existing)``.

    Parameters
    ----------
    corners : (C, 2) float32 from :func:`candidates`, strongest first
    existing : (P, 2) float32 positions of the tracks that continue into this frame
    shape : (H, W) of the image
    params : DetectParams

    Returns
    -------
    (Q, 2) float32, strongest first
    """
    room = params.max_features - existing.shape[0]
    if room <= 0 or corners.shape[0] == 0:
        return np.zeros((0, 2), np.float32)
    free = free_mask(shape, existing, params.min_distance_px, params.border_px)
    col = np.rint(corners[:, 0]).astype(np.int64)
    row = np.rint(corners[:, 1]).astype(np.int64)
    return corners[free[row, col] > 0][:room]


def detect(image: NDArray[np.uint8], existing: NDArray[np.float32], params: DetectParams) -> NDArray[np.float32]:
    """New corners away from ``existing`` tracks: :func:`select` of :func:`candidates`."""
    return select(candidates(image, params), existing, image.shape[:2], params)
