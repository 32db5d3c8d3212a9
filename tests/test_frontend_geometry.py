"""Front end on exactly shifted textures: disparity, temporal tracks, and the stereo checks."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from frontend_synth import shifted, spectrum, stereo_sequence
from visslam.frontend.detect import detect
from visslam.frontend.flow import forward_backward
from visslam.frontend.params import DetectParams, FlowParams, FrontendParams, StereoParams
from visslam.frontend.pipeline import track_sequence
from visslam.frontend.stereo import match_right

SHAPE = (240, 320)


@pytest.mark.parametrize("disparity", [3.25, 7.6, 18.4])
def test_fronto_parallel_plane_disparity_is_recovered(disparity):
    spec = spectrum(SHAPE, seed=11)
    left, right = shifted(spec), shifted(spec, du=disparity)
    pts = detect(left, np.zeros((0, 2), np.float32), DetectParams())
    assert len(pts) > 100
    pts_right, ok = match_right(left, right, pts, None, StereoParams())
    err = (pts[ok, 0] - pts_right[ok, 0]) - disparity
    assert ok.mean() > 0.9  # only the ones whose match leaves the image fail
    assert np.median(np.abs(err)) <= 0.1
    assert np.mean(np.abs(err) <= 0.1) > 0.9
    assert np.percentile(np.abs(pts_right[ok, 1] - pts[ok, 1]), 95) < 0.1  # the images have no row shift


def test_stereo_refuses_a_row_shift_beyond_the_limit():
    spec = spectrum(SHAPE, seed=12)
    left = shifted(spec)
    pts = detect(left, np.zeros((0, 2), np.float32), DetectParams())
    for dv, accepted in ((0.6, True), (2.5, False)):
        right = shifted(spec, du=5.0, dv=dv)
        pts_right, ok = match_right(left, right, pts, None, StereoParams(max_row_diff_px=1.0))
        assert (ok.mean() > 0.9) if accepted else (ok.mean() == 0.0), (dv, ok.mean())


def test_stereo_refuses_negative_disparity():
    spec = spectrum(SHAPE, seed=13)
    left, right = shifted(spec), shifted(spec, du=-4.0)  # the right image shifted the wrong way
    pts = detect(left, np.zeros((0, 2), np.float32), DetectParams())
    _, ok = match_right(left, right, pts, None, StereoParams())
    assert not ok.any()


def test_back_check_keeps_true_matches_and_rejects_most_false_ones():
    spec = spectrum(SHAPE, seed=14)
    left = shifted(spec)
    pts = detect(left, np.zeros((0, 2), np.float32), DetectParams())
    _, ok_true, _ = forward_backward(left, shifted(spec, du=2.3, dv=-1.1), pts, None, FlowParams(), 0.5)
    other = shifted(spectrum(SHAPE, seed=99))  # unrelated texture: no true match anywhere
    _, ok, _ = forward_backward(left, other, pts, None, FlowParams(), threshold_px=0.5)
    _, ok_loose, _ = forward_backward(left, other, pts, None, FlowParams(), threshold_px=1e9)
    assert ok_true.mean() > 0.95
    # LK alone "converges" for most points of the unrelated image; the round trip removes most
    # of those (the rest return to a local minimum: RANSAC's job)
    assert ok_loose.mean() > 0.5 and ok.mean() < 0.25 * ok_loose.mean()


@pytest.mark.slow
def test_sideways_translation_is_tracked_with_subpixel_error():
    step = (1.7, 0.35)
    pairs = stereo_sequence(SHAPE, seed=15, disparity_px=6.5, step_px=step, n_frames=8)
    obs = track_sequence(pairs, len(pairs)).observations
    errors = []
    long_tracks = 0
    for j in range(obs.n_landmarks):
        m = obs.landmark == j
        f, z = obs.frame[m], obs.z_px[m]
        expected = z[0, :2] - np.outer(f - f[0], step)  # the texture slides by -step per frame
        errors.append(z[:, :2] - expected)
        long_tracks += len(f) == len(pairs)
    e = np.abs(np.concatenate(errors))
    assert long_tracks > 100  # most tracks live through all 8 frames
    assert np.median(e) < 0.05 and np.percentile(e, 99) < 0.5
    d = obs.z_px[:, 0] - obs.z_px[:, 2]
    assert np.median(np.abs(d - 6.5)) <= 0.1


def test_count_stays_near_the_cap_with_redetection():
    pairs = stereo_sequence(SHAPE, seed=16, disparity_px=5.0, step_px=(6.0, 0.0), n_frames=8)  # fast: many leave
    params = replace(FrontendParams(), detect=replace(DetectParams(), max_features=120))
    res = track_sequence(pairs, len(pairs), params)
    counts = np.array([s.tracks for s in res.stats])  # tracks alive per frame (short ones included)
    assert counts.max() <= 120
    assert counts.min() >= 0.9 * 120
    assert res.observations.per_frame_counts().max() <= 120
    assert sum(s.new for s in res.stats[1:]) > 0  # the ones leaving were replaced


def test_threads_do_not_change_the_result():
    pairs = stereo_sequence(SHAPE, seed=17, disparity_px=5.0, step_px=(3.0, -1.0), n_frames=6)
    a = track_sequence(pairs, len(pairs), concurrent=True).observations
    b = track_sequence(pairs, len(pairs), concurrent=False).observations
    assert np.array_equal(a.z_px, b.z_px) and np.array_equal(a.landmark, b.landmark)


def test_a_still_camera_keeps_its_tracks():
    pairs = stereo_sequence(SHAPE, seed=18, disparity_px=5.0, step_px=(0.0, 0.0), n_frames=5)
    res = track_sequence(pairs, len(pairs))
    assert {s.model for s in res.stats[1:]} == {"homography"}  # no motion: F is undefined
    assert sum(s.lost_ransac for s in res.stats) == 0
    assert res.observations.n_landmarks == res.stats[0].new  # nothing lost, nothing new


def test_prefetch_keeps_order_and_raises_at_the_failing_frame():
    from visslam.errors import ImageError
    from visslam.frontend.images import prefetch

    def read(k: int) -> int:
        if k == 3:
            raise ImageError(f"frame {k}")
        return 10 * k

    got = []
    with pytest.raises(ImageError, match="frame 3"):
        for value, seconds in prefetch(read, range(6)):
            got.append(value)
            assert seconds >= 0
    assert got == [0, 10, 20]
    assert [v for v, _ in prefetch(read, range(3))] == [0, 10, 20]
