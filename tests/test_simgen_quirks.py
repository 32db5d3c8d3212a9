"""The course files' calibration quirks as scenario options (``[camera]
invert_stored_translation``, ``stored_translation_offset_m``, ``[imu] velocity_scale``): each is
stored as the real files store it, recorded in the truth (``gt_imu_T_cam``,
``gt_velocity_scale``), and found by the doctor from the data alone; without them the files are
what they were (no truth key, the doctor finds nothing)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.core import se3
from visslam.diagnostics import scale, translation
from visslam.filter.run import resolve_extrinsic
from visslam.io.npz import load_dataset, save_dataset

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"
LEVER_ARM = [1.2, -0.35, 0.7]  # camera in the IMU frame (m), like 0027.npz's rig (tests/test_doctor_checks.py)
SEED = 5


def drive(fmt: str = "B", **changes):
    sc = override(load_scenario(SCENARIO), camera__imu_t_cam_m=LEVER_ARM, trajectory__n_frames=400, **changes)
    return generate(sc, seed=SEED, format=fmt)


@pytest.fixture(scope="module")
def plain():
    return drive()


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["A", "B"])
def test_inverted_translation_is_stored_as_the_course_files_do(plain, fmt, tmp_path):
    bad = drive(fmt, camera__invert_stored_translation=True)
    true = plain.camera.imu_T_cam
    np.testing.assert_allclose(bad.ground_truth.imu_T_cam, true, atol=0)
    path = save_dataset(bad, tmp_path / "q.npz", format=fmt)
    with np.load(path, allow_pickle=False) as z:
        stored = z["cam_T_imu" if fmt == "A" else "imu_T_cam"]
        np.testing.assert_allclose(z["gt_imu_T_cam"], true, atol=1e-12)
    want = se3.inverse(true) if fmt == "A" else true
    np.testing.assert_allclose(stored[:3, :3], want[:3, :3], atol=1e-12)  # the rotation is right
    np.testing.assert_allclose(stored[:3, 3], se3.inverse(want)[:3, 3], atol=1e-12)  # the inverse's translation
    if fmt == "A":  # 0027.npz's numbers: cam_T_imu carries the camera's position in the IMU frame
        np.testing.assert_allclose(stored[:3, 3], LEVER_ARM, atol=1e-12)
    loaded = load_dataset(path)
    np.testing.assert_allclose(loaded.ground_truth.imu_T_cam, true, atol=1e-12)
    np.testing.assert_array_equal(loaded.observations.z_px, plain.observations.z_px)  # seen by the true rig
    r = translation.diagnose(loaded)
    assert r.verdict == "inverted"
    fixed, info = resolve_extrinsic(loaded, "auto")  # the default run's fix recovers the truth
    assert "translation inverted" in info
    np.testing.assert_allclose(fixed.camera.imu_T_cam, true, atol=1e-9)


@pytest.mark.slow
def test_offset_translation_is_found_off(plain):
    off = drive(camera__stored_translation_offset_m=[1.0, -1.0, 0.0])
    np.testing.assert_allclose(off.camera.imu_T_cam[:3, 3], plain.camera.imu_T_cam[:3, 3] + [1.0, -1.0, 0.0])
    np.testing.assert_allclose(off.ground_truth.imu_T_cam, plain.camera.imu_T_cam, atol=0)
    assert translation.diagnose(off).verdict == "off"


@pytest.mark.slow
def test_velocity_scale_is_stored_and_found(plain, tmp_path):
    fast = drive(imu__velocity_scale=1.02)
    gt = fast.ground_truth
    assert gt.velocity_scale == 1.02
    np.testing.assert_array_equal(gt.linear_velocity_imu, plain.ground_truth.linear_velocity_imu)  # truth unscaled
    # measured = s v + bias + noise: the same noise draws as the plain file
    np.testing.assert_allclose(fast.linear_velocity_imu - 1.02 * gt.linear_velocity_imu,
                               plain.linear_velocity_imu - plain.ground_truth.linear_velocity_imu, atol=1e-12)
    loaded = load_dataset(save_dataset(fast, tmp_path / "s.npz"))
    assert loaded.ground_truth.velocity_scale == 1.02
    r = scale.diagnose(loaded)
    assert r.verdict == "scaled" and abs(r.scale - 1.02) < 3 * r.scale_sd


@pytest.mark.slow
def test_companion_without_quirks_no_truth_keys_and_no_alarm(plain, tmp_path):
    path = save_dataset(plain, tmp_path / "p.npz")
    with np.load(path, allow_pickle=False) as z:
        assert "gt_imu_T_cam" not in z.files and "gt_velocity_scale" not in z.files
    loaded = load_dataset(path)
    assert loaded.ground_truth.imu_T_cam is None and loaded.ground_truth.velocity_scale == 1.0
    assert translation.diagnose(loaded).verdict == "fine"
    assert scale.diagnose(loaded).verdict == "fine"


@pytest.mark.parametrize("key, value, says", [("gt_imu_T_cam", 2 * np.eye(4), "rigid"),
                                              ("gt_velocity_scale", np.array(-1.0), "> 0")])
def test_bad_quirk_truth_is_refused_naming_the_key(plain, tmp_path, key, value, says):
    from visslam.errors import DatasetError

    path = save_dataset(plain, tmp_path / "p.npz")
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members[key] = value
    np.savez(path, **members)
    with pytest.raises(DatasetError, match=f"{key}.*{says}"):
        load_dataset(path)
