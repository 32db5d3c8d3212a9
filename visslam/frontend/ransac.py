"""Outlier rejection between two views of a static scene: RANSAC on the fundamental matrix.

Correct correspondences of a static scene satisfy the epipolar constraint ``x1' F x0 = 0``;
a track that slid onto another surface or a moving object generally does not. The
degenerate cases are handled without throwing good tracks away:

- too few points (fewer than ``min_points``, F needs 8 for a unique RANSAC solution): all kept;
- no motion (median displacement below ``min_motion_px``): F is undefined; a homography
  (the identity, up to noise) is fitted by RANSAC instead, which rejects points that moved;
- pure rotation: every F of the form ``[e]x H`` fits the correct matches, so RANSAC still keeps
  them (it only loses power against outliers lying near the wrong epipolar line);
- OpenCV finding no model: all kept.

OpenCV's RANSAC seeds its own generator per call, so the result is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class RansacParams:
    """RANSAC settings.

    Attributes
    ----------
    threshold_px : largest distance from the epipolar line (or homography transfer error) of an inlier
    confidence : RANSAC's probability of drawing at least one outlier-free sample
    min_points : below this many correspondences nothing is rejected
    min_motion_px : below this median displacement the pair counts as "no motion"
    """

    threshold_px: float = 1.0
    confidence: float = 0.999
    min_points: int = 15
    min_motion_px: float = 0.5


@dataclass(frozen=True)
class RansacResult:
    """Outcome of :func:`epipolar_inliers`.

    Attributes
    ----------
    inliers : (P,) bool
    model : "fundamental", "homography" (no motion) or "none" (nothing rejected)
    reason : why a fallback was taken ("" for the fundamental matrix)
    """

    inliers: NDArray[np.bool_]
    model: str
    reason: str = ""


def epipolar_inliers(p0: NDArray[np.float32], p1: NDArray[np.float32], params: RansacParams) -> RansacResult:
    """Which correspondences ``p0[i] <-> p1[i]`` fit one rigid motion of a static scene.

    Parameters
    ----------
    p0, p1 : (P, 2) float32 pixel positions in the first and second image
    params : RansacParams

    Returns
    -------
    RansacResult
    """
    P = p0.shape[0]
    keep_all = np.ones(P, bool)
    if P < params.min_points:
        return RansacResult(keep_all, "none", f"{P} points < {params.min_points}")
    a = np.ascontiguousarray(p0, dtype=np.float32)
    b = np.ascontiguousarray(p1, dtype=np.float32)
    motion = float(np.median(np.linalg.norm(b - a, axis=1)))
    if motion < params.min_motion_px:
        H, mask = cv2.findHomography(a, b, cv2.RANSAC, params.threshold_px, confidence=params.confidence)
        if H is None or mask is None:
            return RansacResult(keep_all, "none", f"no motion ({motion:.2f} px) and no homography found")
        return RansacResult(mask.reshape(-1).astype(bool), "homography", f"no motion ({motion:.2f} px)")
    F, mask = cv2.findFundamentalMat(a, b, cv2.FM_RANSAC, params.threshold_px, params.confidence)
    if F is None or mask is None or F.shape != (3, 3):
        return RansacResult(keep_all, "none", "no fundamental matrix found")
    return RansacResult(mask.reshape(-1).astype(bool), "fundamental")
