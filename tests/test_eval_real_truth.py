"""``visslam eval`` of a run on the real 0027.npz against the public KITTI 07 truth (TUM, cam0),
skipped when ../shared/data/real is absent."""

from __future__ import annotations

import re

import numpy as np
import pytest

from visslam.cli.main import main


def _ate_rows(text: str) -> dict[str, tuple[float, float]]:
    rows = re.findall(r"^  align (\w+)\s+(\S+)\s+(\S+)$", text, flags=re.M)
    return {a: (float(p), float(r)) for a, p, r in rows}


@pytest.mark.slow
def test_dead_reckoning_on_0027_against_the_kitti_truth(real_data_dir, tmp_path, capsys):
    data, truth = real_data_dir / "0027.npz", real_data_dir / "0027_gt_cam0.tum"
    if not (data.is_file() and truth.is_file()):
        pytest.skip(f"0027.npz or its truth not in {real_data_dir}")
    assert main(["run", str(data), "--mode", "predict", "--out", str(tmp_path / "dr"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["eval", str(tmp_path / "dr"), "--truth", str(truth), "--truth-frame", "cam", "--no-plots"]) == 0
    out = capsys.readouterr().out
    ate = _ate_rows(out)
    assert set(ate) == {"none", "se3"} and all(np.isfinite(v).all() for v in ate.values())
    # measured 16.4 m for the camera (15.8 m for the IMU) with the file's extrinsic, whose lever arm
    # is known to be inverted: through --truth-frame cam the ATE depends on it
    assert 10.0 < ate["se3"][0] < 25.0
    assert "1101 pairs by time stamp" in out and "5 of 1106 run frames without truth left out" in out
    kitti = re.search(r"KITTI odometry (\d+) subsequences of 100..800 m: translation (\S+) %, rotation (\S+) deg/100m",
                      out)
    assert kitti and int(kitti.group(1)) > 100 and 1.0 < float(kitti.group(2)) < 30.0
    assert re.search(r"^pose\s+6\s+1\s+\S+\s+\[.*\]\s+\S+\s+(consistent|optimistic|pessimistic)", out, flags=re.M)
