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

RANSAC's model comes from a minimal sample and is noisy: with forward motion (the epipole in
the image) it kept mismatches tens of pixels off their true epipolar lines and dropped 5-13 %
of good matches in the tests. So the model is refitted to its inliers by least squares (the
8-point algorithm) and the inliers re-chosen by the symmetric epipolar distance, ``refits``
times (a local optimisation step, as in LO-RANSAC).

OpenCV's RANSAC seeds its own generator per call, so the result is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from visslam.frontend.params import RansacParams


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
    inliers = mask.reshape(-1).astype(bool)
    for _ in range(params.refits):
        if inliers.sum() < 8:
            break
        F_ls, _ = cv2.findFundamentalMat(a[inliers], b[inliers], cv2.FM_8POINT)
        if F_ls is None or F_ls.shape != (3, 3):
            break
        refined = epipolar_distance(F_ls, a, b) <= params.threshold_px
        if np.array_equal(refined, inliers):
            break
        inliers = refined
    return RansacResult(inliers, "fundamental")


def epipolar_distance(F: NDArray[np.float64], p0: NDArray[np.float32], p1: NDArray[np.float32]) -> NDArray[np.float64]:
    """(P,) symmetric epipolar distance (px): the larger of ``p1``'s distance from the line
    ``F p0`` and ``p0``'s distance from ``F' p1``.

    Parameters
    ----------
    F : (3, 3) fundamental matrix with ``p1' F p0 = 0``
    p0, p1 : (P, 2) pixel positions
    """
    h0 = np.column_stack([p0, np.ones(len(p0))]).astype(np.float64)
    h1 = np.column_stack([p1, np.ones(len(p1))]).astype(np.float64)
    line1 = h0 @ F.T  # in image 1
    line0 = h1 @ F  # in image 0
    algebraic = np.abs(np.sum(line1 * h1, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        d1 = algebraic / np.linalg.norm(line1[:, :2], axis=1)
        d0 = algebraic / np.linalg.norm(line0[:, :2], axis=1)
    return np.nan_to_num(np.maximum(d0, d1), nan=np.inf)
