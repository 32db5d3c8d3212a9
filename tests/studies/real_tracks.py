"""``python -m tests.studies.real_tracks DATA.npz TRUTH.tum [--truth-frame cam] [--fix-extrinsic auto]``

Where the real-data error comes from (docs/real-data.md, "Where the real-data error comes
from"): the file's IMU and its feature tracks, each held against the truth poses.

1. IMU: the file's twists minus the truth's (``log(T_k^-1 T_k+1) / tau``) per axis: mean, std,
   lag-1 autocorrelation.
2. Tracks against one point: every column with four or more observations is fitted with a
   single world point (robust least squares with the truth poses); the residuals' robust sigma,
   their lag-1 autocorrelation along the track, and the share of columns that stray more than
   5 px, by a jump (a step over 3 px between consecutive frames) or not.
3. Swaps, each one SLAM run with the default filter and the ATE (se3) against the truth: the
   file; its twists replaced by the truth's plus white noise of the measured level; its tracks
   replaced by the fitted points' projections plus white noise (same frames and columns); both;
   the tracks of the columns that stray > 5 px replaced by their projections (exact), or only
   those of the others.

Uses the truth by design (it is a study, not a default). Not part of the test suite (about two
minutes on 0027).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from simgen.fit_tracks import fit_points
from visslam.core import se3
from visslam.core.stereo import observe
from visslam.eval.metrics import ate
from visslam.filter.config import FilterConfig
from visslam.filter.run import resolve_extrinsic, run_filter
from visslam.io.dataset import Dataset, Observations
from visslam.io.npz import load_dataset
from visslam.io.trajectory_files import read_pose_file


def truth_imu_poses(dataset: Dataset, path: str, frame: str) -> tuple[int, np.ndarray]:
    """The first n frames' truth as IMU poses in the run's world (the IMU at frame 0), (n, 4, 4)."""
    T = read_pose_file(path).world_T_body  # frame k = line k (0027's truth: frames 0..1100)
    n = min(T.shape[0], dataset.n_frames)
    T = T[:n]
    if frame == "cam":
        i_T_c = dataset.camera.imu_T_cam
        T = i_T_c @ T @ se3.inverse(i_T_c)
    return n, se3.inverse(T[0]) @ T


def truncate(dataset: Dataset, n: int, observations: Observations | None = None) -> Dataset:
    o = dataset.observations
    if observations is None:
        keep = o.frame < n
        observations = Observations.from_arrays(o.frame[keep], o.landmark[keep], o.z_px[keep], n, o.n_landmarks)
    return replace(dataset, timestamps_s=dataset.timestamps_s[:n], linear_velocity_imu=dataset.linear_velocity_imu[:n],
                   angular_velocity_imu=dataset.angular_velocity_imu[:n], observations=observations, ground_truth=None)


def slam_ate(dataset: Dataset, truth: np.ndarray, config: FilterConfig) -> float:
    return ate(run_filter(dataset, "slam", config).world_T_imu, truth, "se3").position_rmse_m


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data")
    ap.add_argument("truth")
    ap.add_argument("--truth-frame", choices=("imu", "cam"), default="cam")
    ap.add_argument("--fix-extrinsic", default="auto")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    raw = load_dataset(args.data)
    fixed, how = resolve_extrinsic(raw, args.fix_extrinsic)
    print(f"extrinsic: {how}")
    n, truth = truth_imu_poses(fixed, args.truth, args.truth_frame)
    ds = truncate(fixed, n)
    rng = np.random.default_rng(args.seed)

    # 1. IMU against the truth
    tau = ds.tau_s[: n - 1]
    true_twists = se3.log(se3.inverse(truth[:-1]) @ truth[1:]) / tau[:, None]
    err = ds.twists_imu[: n - 1] - true_twists
    for i, name in enumerate(("vx", "vy", "vz", "wx", "wy", "wz")):
        e = err[:, i]
        print(f"IMU {name}: mean {e.mean():+.4f}, std {e.std():.4f}, lag-1 autocorrelation "
              f"{np.corrcoef(e[:-1], e[1:])[0, 1]:+.3f}")
    sigma_imu = err.std(axis=0)

    # 2. tracks against one point per column
    m, res = fit_points(ds, truth)
    o = ds.observations
    fitted = np.isfinite(res[:, 0])
    r = res[fitted]
    mad = 1.4826 * np.median(np.abs(r - np.median(r, axis=0)), axis=0)
    print("track residuals (projection - observation), robust sigma uL vL uR vR: "
          + " ".join(f"{x:.2f}" for x in mad) + " px")
    lm, fr = o.landmark[fitted], o.frame[fitted]
    order = np.lexsort((fr, lm))
    same = lm[order][1:] == lm[order][:-1]
    a, b = r[order][:-1][same, 0], r[order][1:][same, 0]
    small = (np.abs(a) < 10) & (np.abs(b) < 10)
    print(f"lag-1 autocorrelation of uL residuals along tracks {np.corrcoef(a[small], b[small])[0, 1]:.3f}, "
          f"robust std of their steps {1.4826 * np.median(np.abs(b[small] - a[small])):.2f} px")
    worst = np.zeros(o.n_landmarks)
    np.maximum.at(worst, lm, np.abs(r).max(axis=1))
    step = np.zeros(o.n_landmarks)
    np.maximum.at(step, lm[order][1:][same], np.abs(np.diff(r[order], axis=0)[same]).max(axis=1))
    cols = np.isfinite(m[:, 0])
    stray = cols & (worst > 5)
    print(f"columns fitted {cols.sum()}: {stray.sum() / cols.sum():.0%} stray > 5 px from their point; "
          f"{np.mean(step[stray] > 3):.0%} of those by a jump > 3 px between consecutive frames")

    # 3. swaps
    keep = fitted
    F, L = o.frame[keep], o.landmark[keep]
    exact = observe(ds.camera, truth[F], m[L])

    def with_obs(z: np.ndarray, rows: np.ndarray | None = None) -> Observations:
        rows = np.ones(len(F), bool) if rows is None else rows
        return Observations.from_arrays(F[rows], L[rows], z[rows], n, o.n_landmarks)

    white_twists = np.vstack([true_twists, true_twists[-1:]]) + rng.normal(0.0, 1.0, (n, 6)) * sigma_imu
    white_imu = replace(ds, linear_velocity_imu=white_twists[:, :3], angular_velocity_imu=white_twists[:, 3:])
    synthetic = with_obs(exact + rng.normal(0.0, 1.5, exact.shape))
    file_obs = with_obs(o.z_px[keep])
    stray_rows = stray[L]
    cfg = FilterConfig()
    rows = [
        ("the file (columns with a fitted point)", replace(ds, observations=file_obs)),
        ("twists: truth + white noise of the measured std", replace(white_imu, observations=file_obs)),
        ("tracks: fitted points' projections + 1.5 px white", replace(ds, observations=synthetic)),
        ("both", replace(white_imu, observations=synthetic)),
        ("straying columns exact, the others as in the file",
         replace(ds, observations=with_obs(np.where(stray_rows[:, None], exact, o.z_px[keep])))),
        ("straying columns as in the file, the others exact",
         replace(ds, observations=with_obs(np.where(stray_rows[:, None], o.z_px[keep], exact)))),
    ]
    for policy in ("keep", "split"):
        for name, d in rows:
            print(f"ATE se3, default filter, track policy {policy}: {slam_ate(d, truth, replace(cfg, track_policy=policy)):6.2f} m  {name}")


if __name__ == "__main__":
    main()
