"""A dataset's summary: the numbers a user checks first (sizes, tracks, disparity)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from visslam.io.dataset import Dataset


@dataclass(frozen=True)
class DatasetSummary:
    """Summary statistics of a dataset (see :func:`summarize`)."""

    path: str | None
    format: str
    n_frames: int
    n_landmarks: int
    n_observations: int
    duration_s: float
    dt_s: tuple[float, float, float]  # min, median, max
    obs_per_frame: tuple[float, int, int]  # mean, min, max
    track_length: tuple[float, float, int]  # mean, median, max over observed landmarks
    disparity_px: tuple[float, float, float]  # median, min, max
    disparity_nonpositive_fraction: float
    mean_speed_mps: float
    has_ground_truth: bool


def summarize(ds: Dataset) -> DatasetSummary:
    """Compute :class:`DatasetSummary` of ``ds``."""
    obs = ds.observations
    counts = obs.per_frame_counts()
    tracks = obs.track_lengths()
    tracks = tracks[tracks > 0]
    disp = obs.z_px[:, 0] - obs.z_px[:, 2]
    dt = np.diff(ds.timestamps_s) if ds.n_frames > 1 else np.zeros(1)
    nan3 = (float("nan"),) * 3
    return DatasetSummary(
        path=ds.path,
        format=ds.format,
        n_frames=ds.n_frames,
        n_landmarks=ds.n_landmarks,
        n_observations=len(obs),
        duration_s=float(ds.timestamps_s[-1] - ds.timestamps_s[0]),
        dt_s=(float(dt.min()), float(np.median(dt)), float(dt.max())),
        obs_per_frame=(float(counts.mean()), int(counts.min()), int(counts.max())),
        track_length=(float(tracks.mean()), float(np.median(tracks)), int(tracks.max()))
        if tracks.size else (0.0, 0.0, 0),
        disparity_px=(float(np.median(disp)), float(disp.min()), float(disp.max())) if disp.size else nan3,
        disparity_nonpositive_fraction=float(np.mean(disp <= 0)) if disp.size else 0.0,
        mean_speed_mps=float(np.linalg.norm(ds.linear_velocity_imu, axis=1).mean()),
        has_ground_truth=ds.ground_truth is not None,
    )


def format_summary(s: DatasetSummary) -> str:
    """Human-readable multi-line text of a summary."""
    lines = [
        f"file            {s.path}",
        f"format          {s.format} ({'imu_T_cam, angular_velocity' if s.format == 'B' else 'cam_T_imu, rotational_velocity'})",
        f"frames N        {s.n_frames}",
        f"duration        {s.duration_s:.3f} s  (dt min/median/max {s.dt_s[0]:.4f} / {s.dt_s[1]:.4f} / {s.dt_s[2]:.4f} s)",
        f"landmarks M     {s.n_landmarks}",
        f"observations    {s.n_observations}",
        f"obs per frame   mean {s.obs_per_frame[0]:.1f}, min {s.obs_per_frame[1]}, max {s.obs_per_frame[2]}",
        f"track length    mean {s.track_length[0]:.1f}, median {s.track_length[1]:.0f}, max {s.track_length[2]} frames",
        (f"disparity       median {s.disparity_px[0]:.2f} px, min {s.disparity_px[1]:.2f}, max {s.disparity_px[2]:.2f}; "
        f"<= 0 in {100 * s.disparity_nonpositive_fraction:.1f} % of observations"),
        f"mean speed      {s.mean_speed_mps:.2f} m/s",
        f"ground truth    {'yes' if s.has_ground_truth else 'no'}",
    ]
    return "\n".join(lines)
