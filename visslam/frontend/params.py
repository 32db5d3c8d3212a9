"""Every setting of the front end, in one place and without OpenCV (the CLI reads the defaults
for its help text without importing cv2). Reasons for the defaults: docs/frontend.md."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class FlowParams:
    """Lucas-Kanade settings.

    Attributes
    ----------
    window_px : side of the square integration window (odd)
    levels : pyramid levels above the full image (displacements up to about
        ``window_px / 2 * 2**levels`` px are found)
    iterations, epsilon_px : stop after this many iterations or a step below ``epsilon_px``
    min_eigen : OpenCV's minimum eigenvalue threshold (textureless windows fail)
    """

    window_px: int = 15
    levels: int = 3
    iterations: int = 30
    epsilon_px: float = 0.01
    min_eigen: float = 1e-4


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
    candidate_factor : corners found per frame, in multiples of ``max_features`` (see :func:`candidates`)
    """

    max_features: int = 200
    min_distance_px: float = 15.0
    quality: float = 0.01
    block_size: int = 5
    border_px: int = 10
    candidate_factor: int = 4


@dataclass(frozen=True)
class StereoParams:
    """Checks of the right match.

    Attributes
    ----------
    max_row_diff_px : largest ``|vL - vR|`` accepted
    min_disparity_px : the disparity must be strictly greater than this
    back_threshold_px : largest left-right-left round-trip distance
    flow : FlowParams of the left-right search (more pyramid levels than in time: near
        points have large disparities)
    """

    max_row_diff_px: float = 1.0
    min_disparity_px: float = 0.0
    back_threshold_px: float = 0.5
    flow: FlowParams = FlowParams(levels=4)


@dataclass(frozen=True)
class RansacParams:
    """RANSAC settings.

    Attributes
    ----------
    threshold_px : largest distance from the epipolar line (or homography transfer error) of an inlier
    confidence : RANSAC's probability of drawing at least one outlier-free sample
    min_points : below this many correspondences nothing is rejected
    min_motion_px : below this median displacement the pair counts as "no motion"
    refits : least-squares refits of the fundamental matrix to its inliers
    """

    threshold_px: float = 1.0
    confidence: float = 0.999
    min_points: int = 15
    min_motion_px: float = 0.5
    refits: int = 2


@dataclass(frozen=True)
class FrontendParams:
    """Every setting of the front end (defaults and their reasons in docs/frontend.md).

    Attributes
    ----------
    detect : DetectParams (cap, minimum distance, quality)
    stereo : StereoParams (row check, disparity, back check, left-right flow)
    flow : FlowParams of the temporal left-left tracking
    fb_threshold_px : largest forward-backward round trip of a temporal track
    ransac : RansacParams
    predict_motion : start the temporal search at the track's previous image motion
        (constant image velocity) rather than where it was
    min_track_length : tracks observed in fewer frames are left out of the output (the real
        course files have none shorter than 3)
    """

    detect: DetectParams = field(default_factory=DetectParams)
    stereo: StereoParams = field(default_factory=StereoParams)
    flow: FlowParams = field(default_factory=FlowParams)
    fb_threshold_px: float = 0.5
    ransac: RansacParams = field(default_factory=RansacParams)
    predict_motion: bool = True
    min_track_length: int = 3
