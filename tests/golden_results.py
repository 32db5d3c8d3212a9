"""Stored results of today's filters, the safety net of the filter-core redesign (issue 18).

``python -m tests.golden_results --write`` runs every SLAM variant x landmark chart, and the
predict and mapping modes, on a short generated scenario (``loop_small`` cut to 150 frames,
with outliers so the gate acts and track splits happen) and on the first frames of the real
``03.npz`` (when present), and stores poses, pose covariances, landmark means and covariances
and the NIS records in ``tests/data/golden/filter_golden.npz``. ``tests/test_filter_golden.py``
reruns the same cases and compares them with the stored arrays.

The file was written by main's code before the redesign (commit c684517); rewrite it only for
a deliberate change of the maths, and say so in the commit.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "data" / "golden" / "filter_golden.npz"
SCENARIO = REPO / "scenarios" / "loop_small.toml"
REAL_FRAMES = 60  # of 03.npz: enough frames for track ends, splits and the gate

# (case name, mode, FilterConfig options); every case runs on the synthetic scenario, the
# "real_" ones on the slice of 03.npz
SLAM_CASES = [(f"slam_{v}_{c}", "slam", {"variant": v, "landmark_chart": c})
              for v in ("ekf", "fej", "inekf") for c in ("cartesian", "inverse_depth")]
CASES = SLAM_CASES + [
    ("predict", "predict", {}),
    ("mapping", "mapping", {}),
    ("slam_ekf_cartesian_joseph_keep", "slam", {"variant": "ekf", "landmark_chart": "cartesian",
                                                "covariance_update": "joseph", "track_policy": "keep"}),
    ("slam_inekf_inverse_depth_level", "slam", {"velocity_frame": "level"}),
    ("slam_fej_cartesian_level", "slam", {"variant": "fej", "landmark_chart": "cartesian", "velocity_frame": "level"}),
]
REAL_CASES = [("real_slam_default", "slam", {"fix_extrinsic": "auto"}),
              ("real_slam_ekf_cartesian", "slam", {"variant": "ekf", "landmark_chart": "cartesian", "fix_extrinsic": "auto"})]
FIELDS = ("world_T_imu", "pose_covariance", "m_world", "landmark_covariance", "nis", "nis_frame", "nis_landmark",
          "n_updates", "n_rejected", "n_skipped", "n_initialized", "n_split", "landmark_chart_coordinates",
          "landmark_chart_covariance")


def synthetic_dataset():
    from simgen.generate import generate
    from simgen.scenario import load_scenario, override

    sc = override(load_scenario(SCENARIO), trajectory__n_frames=150, camera__outlier_fraction=0.05)
    return generate(sc, seed=3)


def head(dataset, n_frames: int):
    """The first ``n_frames`` frames of a dataset (observations of later frames dropped)."""
    from visslam.io.dataset import Observations

    obs = dataset.observations
    keep = obs.frame < n_frames
    sub = Observations.from_arrays(obs.frame[keep], obs.landmark[keep], obs.z_px[keep], n_frames, obs.n_landmarks)
    return replace(dataset, timestamps_s=dataset.timestamps_s[:n_frames],
                   linear_velocity_imu=dataset.linear_velocity_imu[:n_frames],
                   angular_velocity_imu=dataset.angular_velocity_imu[:n_frames], observations=sub, ground_truth=None)


def real_dataset(real_dir: Path):
    from visslam.io.npz import load_dataset

    return head(load_dataset(real_dir / "03.npz"), REAL_FRAMES)


def run_case(dataset, mode: str, options: dict) -> dict[str, np.ndarray]:
    """The stored arrays of one case (None fields left out)."""
    from visslam.filter.config import FilterConfig
    from visslam.filter.noise import from_dataset
    from visslam.filter.run import run_filter

    noise = from_dataset(dataset) if dataset.noise is not None else FilterConfig().noise
    result = run_filter(dataset, mode, FilterConfig(noise=noise, **options))
    return {f: np.asarray(getattr(result, f)) for f in FIELDS if getattr(result, f) is not None}


def all_cases(real_dir: Path | None) -> dict[str, tuple]:
    """name -> (dataset factory, mode, options)."""
    out = {name: (synthetic_dataset, mode, opts) for name, mode, opts in CASES}
    if real_dir is not None and (real_dir / "03.npz").is_file():
        def real():
            return real_dataset(real_dir)
        out.update({name: (real, mode, opts) for name, mode, opts in REAL_CASES})
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help=f"write {GOLDEN.relative_to(REPO)}")
    p.add_argument("--real", type=Path, default=REPO.parent / "shared" / "data" / "real",
                   help="folder of 03.npz (its real cases are skipped when absent)")
    args = p.parse_args(argv)
    arrays: dict[str, np.ndarray] = {}
    cache: dict = {}
    for name, (factory, mode, opts) in all_cases(args.real).items():
        if factory not in cache:
            cache[factory] = factory()
        ds = cache[factory]
        for field, a in run_case(ds, mode, opts).items():
            arrays[f"{name}/{field}"] = a
        print(f"{name}: {mode} {opts}")
    if not args.write:
        print("dry run; --write stores them")
        return 0
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    tmp = GOLDEN.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(GOLDEN)
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size / 1e3:.0f} kB, {len(arrays)} arrays)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
