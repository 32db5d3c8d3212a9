"""Any filter's estimate as a :class:`~visslam.filter.result.FilterResult`, so that ``eval``,
``montecarlo`` and ``compare`` score it exactly as they score the built-in filters.

What a run file can be (told apart by content, not by name):

- the toolkit's own ``results.npz`` (``visslam run``; every FilterResult field);
- an estimate npz or text file (:mod:`visslam.io.estimate`), its pose covariance converted to
  the harness's right perturbation;
- TUM or KITTI poses without covariance (errors only; the NEES rows say "no covariance").
  KITTI poses carry no time stamps: they take the frame times they are compared at.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from visslam.errors import DatasetError
from visslam.filter.result import FilterResult
from visslam.io.estimate import Estimate, read_estimate
from visslam.io.trajectory_files import numeric_lines, read_pose_file

TIME_MATCH_S = 1e-6  # an estimate's time stamps are the dataset's, to the printed precision
NO_COVARIANCE = "none"  # info["pose_covariance"] / info["landmark_covariance"] of a run without one
INTERNAL_KEYS = ("timestamps_s", "mode")  # an npz with these is visslam's own results.npz


def result_from_estimate(est: Estimate, source: str = "") -> FilterResult:
    """The FilterResult of ``est`` in the harness's convention (pose covariance NaN when absent,
    landmarks NaN where unmapped; per-frame counters zero: an external filter does not report them).

    Parameters
    ----------
    est : a validated estimate (:func:`visslam.io.estimate.read_estimate` or ``validate``)
    source : where it came from, for the report
    """
    r = est.to_right()
    N = r.n_poses
    P = r.pose_covariances
    m = r.m_world if r.m_world is not None else np.zeros((0, 3))
    M = m.shape[0]
    C = r.landmark_covariance if r.landmark_covariance is not None else np.full((M, 3, 3), np.nan)
    nis = r.nis if r.nis is not None else np.zeros(0)
    zeros = np.zeros(N, dtype=np.int64)
    info = {"filter": "external", "landmark_chart": "cartesian", "source": source,
            "covariance_convention": est.covariance_convention.value,
            "pose_covariance": "given" if P is not None else NO_COVARIANCE,
            "landmark_covariance": "given" if r.landmark_covariance is not None else
            (NO_COVARIANCE if M else "no landmarks"),
            # the gate the filter declared (NIS test truncated at it), else none
            "gate_probability": f"{est.gate_probability!r}" if est.gate_probability is not None else "1"}
    return FilterResult(
        mode="slam" if M else "predict", timestamps_s=r.time_stamps, world_T_imu=r.poses,
        pose_covariance=P if P is not None else np.full((N, 6, 6), np.nan),
        m_world=m, landmark_covariance=C, landmark_initialized=np.all(np.isfinite(m), axis=1),
        n_updates=zeros, n_rejected=zeros, n_skipped=zeros, n_initialized=zeros,
        nis=nis, nis_frame=np.full(nis.size, -1, dtype=np.int64), nis_landmark=np.full(nis.size, -1, dtype=np.int64),
        frame_time_s=np.zeros(N), wall_time_s=float("nan"), info=info)


def _numbers_per_line(p: Path) -> int:
    lines = numeric_lines(p)
    if not lines:
        raise DatasetError(p, None, "has no poses (empty, or comments only)")
    return len(lines[0][1])


def is_internal_results(path: Path) -> bool:
    """True for visslam's own ``results.npz`` (an npz with ``timestamps_s`` and ``mode``)."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = {n[:-4] for n in zf.namelist() if n.endswith(".npy")}
    except (OSError, zipfile.BadZipFile):
        return False
    return all(k in names for k in INTERNAL_KEYS)


def load_run(path: str | os.PathLike[str], frame_times_s: NDArray | None = None) -> FilterResult:
    """A run file of any kind (see the module docstring) as a FilterResult.

    Parameters
    ----------
    path : results.npz, an estimate (npz or text), or TUM / KITTI poses
    frame_times_s : (N,) the frame times KITTI poses are given (line k = frame k); None gives
        them the frame indices as times (then they pair with KITTI truth by index only)

    Raises
    ------
    DatasetError
        one line naming the file and field (shape, non-finite value, undeclared convention, ...).
    """
    from visslam.io.results import load_result

    p = Path(path)
    if p.is_file() and zipfile.is_zipfile(p):
        if is_internal_results(p):
            return load_result(p)
        return result_from_estimate(read_estimate(p), str(p))
    if p.suffix.lower() == ".npz":
        return load_result(p)  # its own one-line errors (no such file, not an npz archive)
    if p.is_file() and _numbers_per_line(p) == 12:
        poses = read_pose_file(p)
        N = poses.n_poses
        if frame_times_s is not None and len(frame_times_s) != N:
            raise DatasetError(p, None, f"{N} KITTI poses but the dataset has {len(frame_times_s)} frames "
                                        "(line k is frame k)")
        t = np.asarray(frame_times_s, dtype=np.float64) if frame_times_s is not None else np.arange(N, dtype=float)
        result = result_from_estimate(Estimate(t, np.moveaxis(poses.world_T_body, 0, -1)), str(p))
        if frame_times_s is None:
            result.info["time_stamps"] = "frame index"
        return result
    return result_from_estimate(read_estimate(p), str(p))


def check_frame_times(result: FilterResult, frame_times_s: NDArray, path: object) -> None:
    """Raise DatasetError (naming ``path`` and ``time_stamps``) unless the run has one pose per
    dataset frame at the dataset's time stamps."""
    t = np.asarray(result.timestamps_s)
    ref = np.asarray(frame_times_s)
    if t.shape != ref.shape:
        raise DatasetError(path, "time_stamps", f"{t.size} poses but the dataset has {ref.size} frames "
                                                "(one pose per frame, at its time stamp)")
    off = np.flatnonzero(np.abs(t - ref) > TIME_MATCH_S)
    if off.size:
        j = int(off[0])
        raise DatasetError(path, "time_stamps", f"pose {j}: {t[j]:.9f} s, but the dataset's frame {j} is at "
                                                f"{ref[j]:.9f} s")


def check_landmark_count(result: FilterResult, n_columns: int, path: object) -> None:
    """Raise DatasetError unless the run's landmarks are the dataset's columns (or absent)."""
    M = result.m_world.shape[0]
    if M and M != n_columns:
        raise DatasetError(path, "m_world", f"{M} landmarks but the dataset has {n_columns} landmark columns "
                                            "(column j of m_world is the dataset's column j)")


def is_external(result: FilterResult) -> bool:
    return result.info.get("filter") == "external"


def missing_covariances(result: FilterResult) -> tuple[str, ...]:
    """The quantities an external run gave no covariance for ("pose" rows, "landmark")."""
    if not is_external(result):
        return ()
    out: tuple[str, ...] = ()
    if result.info.get("pose_covariance") == NO_COVARIANCE:
        out += ("pose", "position", "rotation")
    if result.info.get("landmark_covariance") == NO_COVARIANCE:
        out += ("landmark",)
    return out


def with_landmark_columns(result: FilterResult, n_columns: int) -> FilterResult:
    """An external run without landmarks given the dataset's ``n_columns`` as never mapped (NaN),
    so it is scored against a truth with landmarks like a run that mapped none."""
    from dataclasses import replace

    if result.m_world.shape[0] or not n_columns:
        return result
    return replace(result, m_world=np.full((n_columns, 3), np.nan),
                   landmark_covariance=np.full((n_columns, 3, 3), np.nan),
                   landmark_initialized=np.zeros(n_columns, dtype=bool))


def prepare_for_dataset(result: FilterResult, frame_times_s: NDArray, n_columns: int, path: object) -> FilterResult:
    """An external run checked against its dataset (one pose per frame at the frame's time, the
    dataset's landmark columns) and padded to them; the toolkit's own runs pass unchanged."""
    if not is_external(result):
        return result
    check_frame_times(result, frame_times_s, path)
    check_landmark_count(result, n_columns, path)
    return with_landmark_columns(result, n_columns)
