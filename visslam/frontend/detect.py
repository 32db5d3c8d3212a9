"""Shi-Tomasi corners (``cv2.goodFeaturesToTrack``) in the image regions no track covers."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class DetectParams:
    """Corner detection settings.

    Attributes
    ----------
    max_features : cap on tracks per frame (new corners fill up to it)
    min_distance_px : least distance between corners, and the radius kept free around tracks
    quality : corners weaker than ``quality`` times the strongest one are dropped
    block_size : window of the corner measure (px)
    border_px : no corner this close to the image edge (the flow window must fit)
    """

    max_features: int = 300
    min_distance_px: float = 15.0
    quality: float = 0.01
    block_size: int = 5
    border_px: int = 10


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


def detect(image: NDArray[np.uint8], existing: NDArray[np.float32], params: DetectParams) -> NDArray[np.float32]:
    """New corners away from ``existing`` tracks, at most ``max_features - len(existing)``.

    Parameters
    ----------
    image : (H, W) uint8 left image
    existing : (P, 2) float32 positions of the tracks that continue into this frame
    params : DetectParams

    Returns
    -------
    (Q, 2) float32 corners (integer pixel positions), strongest first (OpenCV's order)
    """
    room = params.max_features - existing.shape[0]
    if room <= 0:  # goodFeaturesToTrack reads maxCorners <= 0 as "no limit"
        return np.zeros((0, 2), np.float32)
    mask = free_mask(image.shape[:2], existing, params.min_distance_px, params.border_px)
    corners = cv2.goodFeaturesToTrack(image, maxCorners=room, qualityLevel=params.quality,
                                      minDistance=params.min_distance_px, mask=mask, blockSize=params.block_size)
    if corners is None:
        return np.zeros((0, 2), np.float32)
    return corners.reshape(-1, 2).astype(np.float32)
