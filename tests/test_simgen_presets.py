"""The KITTI-like presets look like the real course files they imitate."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario
from visslam.io.npz import load_dataset

ROOT = Path(__file__).resolve().parents[1]
# as tests/conftest.py's real_data_dir finds it (the sizing tool reads it outside pytest)
REAL = Path(os.environ.get("VISSLAM_REAL_DATA", ROOT.parent / "shared" / "data" / "real"))


def stats(d) -> dict[str, float]:
    o = d.observations
    z = o.z_px
    return {
        "N": d.n_frames,
        "M": d.n_landmarks,
        "obs_per_frame": float(o.per_frame_counts().mean()),
        "track_mean": float(o.track_lengths().mean()),
        "track_median": float(np.median(o.track_lengths())),
        "track_max": float(o.track_lengths().max()),
        "disparity_nonpositive": float(np.mean(z[:, 0] - z[:, 2] <= 0)),
        "disparity_median": float(np.median(z[:, 0] - z[:, 2])),
        "dv_median": float(np.median(np.abs(z[:, 1] - z[:, 3]))),
        "dt_median": float(np.median(np.diff(d.timestamps_s))),
        "speed": float(np.mean(np.linalg.norm(d.linear_velocity_imu, axis=1))),
    }


@pytest.mark.slow
def test_kitti03_like_matches_the_real_03(real_data_dir):
    real = load_dataset(real_data_dir / "03.npz")
    synth = generate(load_scenario(ROOT / "scenarios" / "kitti03_like.toml"))
    r, s = stats(real), stats(synth)
    assert s["N"] == r["N"]
    np.testing.assert_allclose(synth.camera.K, real.camera.K, atol=1e-6)
    assert synth.camera.baseline_m == pytest.approx(real.camera.baseline_m)
    for key, rel in [
        ("M", 0.1),
        ("obs_per_frame", 0.1),
        ("track_mean", 0.15),
        ("disparity_median", 0.15),
        ("dv_median", 0.15),
        ("dt_median", 0.01),
        ("speed", 0.05),
    ]:
        assert s[key] == pytest.approx(r[key], rel=rel), f"{key}: synthetic {s[key]:.4g} vs real {r[key]:.4g}"
    assert abs(s["track_median"] - r["track_median"]) <= 3
    # the real tails: long tracks (far scenery) and ~1 % of disparities <= 0 (noise on far points)
    assert s["track_max"] >= 0.8 * r["track_max"], f"longest track {s['track_max']} vs {r['track_max']}"
    assert 0.5 < s["disparity_nonpositive"] / r["disparity_nonpositive"] < 2, (
        f"disparity <= 0: {s['disparity_nonpositive']:.4f} vs {r['disparity_nonpositive']:.4f}"
    )


@pytest.mark.slow
def test_kitti10_like_is_sized_like_the_real_10():
    d = generate(load_scenario(ROOT / "scenarios" / "kitti10_like.toml"))
    assert d.n_frames == 3026
    assert d.n_landmarks == pytest.approx(13289, rel=0.1)  # M of the real 10.npz (FORMAT.md)
