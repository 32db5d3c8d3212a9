"""Test oracle: the KITTI odometry devkit's error, transcribed loop by loop from
``devkit_odometry/cpp/evaluate_odometry.cpp`` (trajectoryDistances, lastFrameFromSegmentLength,
rotationError, translationError, calcSequenceErrors, saveStats), in double precision.

Written apart from ``visslam.eval.kitti_metric`` (no shared code) so that the package's
vectorized version can be checked against it.
"""

from __future__ import annotations

import math

import numpy as np

LENGTHS = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0]
STEP_SIZE = 10


def trajectory_distances(poses):
    dist = [0.0]
    for i in range(1, len(poses)):
        P1, P2 = poses[i - 1], poses[i]
        dx = P1[0][3] - P2[0][3]
        dy = P1[1][3] - P2[1][3]
        dz = P1[2][3] - P2[2][3]
        dist.append(dist[i - 1] + math.sqrt(dx * dx + dy * dy + dz * dz))
    return dist


def last_frame_from_segment_length(dist, first_frame, length):
    for i in range(first_frame, len(dist)):
        if dist[i] > dist[first_frame] + length:
            return i
    return -1


def rotation_error(pose_error):
    a, b, c = pose_error[0][0], pose_error[1][1], pose_error[2][2]
    d = 0.5 * (a + b + c - 1.0)
    return math.acos(max(min(d, 1.0), -1.0))


def translation_error(pose_error):
    dx, dy, dz = pose_error[0][3], pose_error[1][3], pose_error[2][3]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


def calc_sequence_errors(poses_gt, poses_result):
    """List of (first_frame, r_err / len, t_err / len, len), in the devkit's order."""
    err = []
    dist = trajectory_distances(poses_gt)
    for first_frame in range(0, len(poses_gt), STEP_SIZE):
        for length in LENGTHS:
            last_frame = last_frame_from_segment_length(dist, first_frame, length)
            if last_frame == -1:
                continue
            pose_delta_gt = np.linalg.inv(poses_gt[first_frame]) @ poses_gt[last_frame]
            pose_delta_result = np.linalg.inv(poses_result[first_frame]) @ poses_result[last_frame]
            pose_error = np.linalg.inv(pose_delta_result) @ pose_delta_gt
            r_err = rotation_error(pose_error)
            t_err = translation_error(pose_error)
            err.append((first_frame, r_err / length, t_err / length, length, last_frame))
    return err


def stats(err):
    """saveStats: mean t_err and mean r_err over all subsequences (m/m, rad/m)."""
    t_err = 0.0
    r_err = 0.0
    for e in err:
        t_err += e[2]
        r_err += e[1]
    num = float(len(err))
    return t_err / num, r_err / num
