"""The doctor's calibration and noise checks: each finds its defect planted in a simgen file and
raises no alarm without it (fixed seeds), and what each says on the two real files.

The synthetic drive is ``loop_small`` (400 frames around a city block, 6 m/s, corners at 0.6
rad/s) with the lever arm of the real 0027.npz's rig (camera 1.2 m ahead, 0.35 m right and
0.7 m above the IMU). Planted defects, each the real files' kind: the extrinsic translation
replaced by that of the inverse transform (format B and, through the file, format A), the
translation moved by a metre, velocities read 2 % high, known noise levels, random-walk pixel
errors, frames that repeat the previous frame's features.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import main
from visslam.core import se3
from visslam.core.stereo import StereoCamera
from visslam.diagnostics import noise, repeats, scale, translation, twoframe
from visslam.diagnostics.fixes import flip_extrinsic, invert_translation
from visslam.filter.run import resolve_extrinsic
from visslam.io.dataset import Observations
from visslam.io.npz import load_dataset, save_dataset

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"
LEVER_ARM = [1.2, -0.35, 0.7]  # camera in the IMU frame (m), like 0027.npz's rig
SEED = 5


def drive(n_frames: int = 400, seed: int = SEED, **changes) -> object:
    return generate(override(load_scenario(SCENARIO), camera__imu_t_cam_m=LEVER_ARM,
                             trajectory__n_frames=n_frames, **changes), seed=seed)


@pytest.fixture(scope="module")
def lever():
    return drive()


def with_extrinsic(ds, imu_T_cam):
    cam = ds.camera
    return dataclasses.replace(ds, camera=StereoCamera(cam.K, cam.baseline_m, np.asarray(imu_T_cam)))


def inverted_b(ds):
    """Format B's mistake: imu_T_cam's translation is that of cam_T_imu."""
    X = np.array(ds.camera.imu_T_cam)
    X[:3, 3] = se3.inverse(X)[:3, 3]
    return with_extrinsic(ds, X)


def edit_npz(path: Path, **arrays) -> None:
    with np.load(path, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    members.update(arrays)
    np.savez(path, **members)


# --- extrinsic translation ------------------------------------------------------------------------

@pytest.mark.slow
def test_right_translation_is_fine(lever):
    r = translation.diagnose(lever)
    assert r.verdict == "fine" and r.fix == ""
    assert r.chi2_given < r.limit < r.chi2_inverted
    assert r.describe().startswith("extrinsic translation: fine;") and "\n" not in r.describe()
    # the fit: horizontal lever arm within 4 sigma of the truth, the vertical unobserved (no pitch, roll)
    ok = np.isfinite(r.fitted_sd)
    assert ok.tolist() == [True, True, False]
    assert np.all(np.abs(r.fitted[ok] - np.array(LEVER_ARM)[ok]) < 4 * r.fitted_sd[ok])


@pytest.mark.slow
def test_inverted_translation_is_found_and_fixed(lever):
    bad = inverted_b(lever)
    r = translation.diagnose(bad)
    assert r.verdict == "inverted" and r.chi2_inverted < r.limit < r.chi2_given
    assert r.fix == "imu_T_cam[:3, 3] = -imu_T_cam[:3, :3] @ imu_T_cam[:3, 3]"
    assert np.allclose(invert_translation(bad).camera.imu_T_cam, lever.camera.imu_T_cam)
    fixed, info = resolve_extrinsic(bad, "auto")
    assert "translation inverted" in info and "rotation unchanged" in info
    assert np.allclose(fixed.camera.imu_T_cam, lever.camera.imu_T_cam)


@pytest.mark.slow
def test_inverted_translation_in_a_format_a_file(lever, tmp_path):
    """0027.npz's mistake: cam_T_imu carries the camera's position in the IMU frame."""
    path = save_dataset(lever, tmp_path / "a.npz", format="A")
    with np.load(path, allow_pickle=False) as z:
        cam_T_imu = z["cam_T_imu"].copy()
    cam_T_imu[:3, 3] = LEVER_ARM
    edit_npz(path, cam_T_imu=cam_T_imu)
    bad = load_dataset(path)
    r = translation.diagnose(bad)
    assert r.verdict == "inverted" and r.fix == "cam_T_imu[:3, 3] = -cam_T_imu[:3, :3] @ cam_T_imu[:3, 3]"
    assert np.allclose(r.inverted, se3.inverse(lever.camera.imu_T_cam)[:3, 3])
    assert np.allclose(invert_translation(bad).camera.imu_T_cam, lever.camera.imu_T_cam)
    assert main(["doctor", str(path)]) == 0


@pytest.mark.slow
def test_mirrored_and_inverted_are_both_fixed_by_auto(lever):
    bad = flip_extrinsic(inverted_b(lever))
    fixed, info = resolve_extrinsic(bad, "auto")
    assert "rotation flipped" in info and "translation inverted" in info
    assert np.allclose(fixed.camera.imu_T_cam, lever.camera.imu_T_cam)
    explicit, name = resolve_extrinsic(bad, "flip+invert-translation")
    assert name == "flip+invert-translation" and np.allclose(explicit.camera.imu_T_cam, lever.camera.imu_T_cam)


@pytest.mark.slow
def test_translation_off_by_a_metre(lever):
    X = np.array(lever.camera.imu_T_cam)
    X[:3, 3] += [1.0, -1.0, 0.0]
    r = translation.diagnose(with_extrinsic(lever, X))
    assert r.verdict == "off" and r.limit < min(r.chi2_given, r.chi2_inverted)
    ok = np.isfinite(r.fitted_sd)
    assert np.all(np.abs(r.fitted[ok] - np.array(LEVER_ARM)[ok]) < 4 * r.fitted_sd[ok])  # the fit finds the truth
    assert "no automatic fix" in r.describe()


def test_straight_driving_is_inconclusive():
    """The first 40 frames of the loop are straight: no turn, no lever arm."""
    straight = drive(40)
    assert np.abs(straight.angular_velocity_imu[:, 2]).max() < 0.05
    r = translation.diagnose(inverted_b(straight))
    assert r.verdict == "inconclusive" and r.fix == "" and "cannot tell" in r.describe()
    assert "nan" not in r.describe()


# --- velocity scale -------------------------------------------------------------------------------

@pytest.mark.slow
def test_velocity_scale_fine(lever):
    r = scale.diagnose(lever)
    assert r.verdict == "fine" and abs(r.scale - 1.0) < 3 * r.scale_sd and r.fix == ""


@pytest.mark.slow
def test_velocity_scale_two_percent_is_found(lever):
    fast = dataclasses.replace(lever, linear_velocity_imu=1.02 * lever.linear_velocity_imu)
    r = scale.diagnose(fast)
    assert r.verdict == "scaled" and abs(r.scale - 1.02) < 3 * r.scale_sd
    assert r.fix == f"linear_velocity = linear_velocity / {r.scale:.4f}"
    assert abs(r.scale / scale.diagnose(lever).scale - 1.02) < 1e-3  # the same noise: s follows the factor


# --- noise ----------------------------------------------------------------------------------------

SIGMA_V, SIGMA_W, SIGMA_PX = 0.3, 0.03, 0.5


@pytest.fixture(scope="module")
def noisy():
    return drive(imu__noise_sigma_v=[SIGMA_V] * 3, imu__noise_sigma_w=[SIGMA_W] * 3,
                 camera__noise_sigma_px=SIGMA_PX)


def test_noise_levels_are_measured(noisy):
    r = noise.diagnose(noisy)
    assert r.verdict == "measured"
    # within 4 standard errors (spread of ten blocks) of the planted levels
    assert np.all(np.abs(r.sigma_v - SIGMA_V) < 4 * r.sigma_v_se), (r.sigma_v, r.sigma_v_se)
    assert np.all(np.abs(r.sigma_w - SIGMA_W) < 4 * r.sigma_w_se), (r.sigma_w, r.sigma_w_se)
    assert np.all(np.abs(r.sigma_px / SIGMA_PX - 1) < 0.1), r.sigma_px
    assert not r.pixel_drift and "(white)" in r.describe()
    flags = r.suggested_options().split()  # the flags carry the measured values
    assert flags[0::2] == ["--sigma-v", "--sigma-w", "--sigma-px"]
    assert np.allclose([float(x) for x in flags[1].split(",")], r.sigma_v, rtol=1e-2)
    assert r.describe().startswith("noise: measured sigma_v ")
    assert "assumed now, the file's noise parameters: 0.3 m/s, 0.03 rad/s, 0.5 px" in r.describe()


def test_noise_levels_follow_the_planted_ones(lever, noisy):
    """Companion: the default scenario's levels (0.05 m/s, 0.005 rad/s, 1 px) are measured as such,
    not as the noisy file's."""
    r = noise.diagnose(lever)
    assert np.all(np.abs(r.sigma_v / 0.05 - 1) < 0.25) and np.all(np.abs(r.sigma_w / 0.005 - 1) < 0.25)
    assert np.all(np.abs(r.sigma_px - 1.0) < 0.1)


def random_walk_pixels(ds, step_px: float, seed: int = 0):
    """The dataset with a random walk of ``step_px`` per frame added along every track."""
    obs = ds.observations
    order = np.lexsort((obs.frame, obs.landmark))
    steps = np.random.default_rng(seed).normal(0.0, step_px, (len(obs), 4))[order]
    walk = np.cumsum(steps, axis=0)
    lm = obs.landmark[order]
    first = np.flatnonzero(np.r_[True, lm[1:] != lm[:-1]])
    walk -= np.repeat(walk[first] - steps[first], np.diff(np.r_[first, lm.size]), axis=0)  # restart per track
    z = np.array(obs.z_px)
    z[order] += walk
    new = Observations.from_arrays(obs.frame, obs.landmark, z, obs.n_frames, obs.n_landmarks)
    return dataclasses.replace(ds, observations=new, ground_truth=None)


def test_pixel_drift_is_detected(noisy):
    """A random walk of 0.3 px per frame on 0.5 px white noise: 0.54 px frame to frame, 0.84 px over 10."""
    r = noise.diagnose(random_walk_pixels(noisy, 0.3))
    assert r.pixel_drift and "(tracks drift: not white)" in r.describe()
    u = [0, 2]  # the v channels' own residual carries vL - vR, whose walk accumulates at any gap
    assert np.all(r.sigma_px_drift[u] > 1.3 * r.sigma_px[u])


# --- repeated frames ------------------------------------------------------------------------------

def with_repeats(ds, frames):
    """Frame k+1's features set to frame k's pixels for each k in ``frames``."""
    obs = ds.observations
    z = np.array(obs.z_px)
    a, b = twoframe.shared_observations(ds)
    sel = np.isin(obs.frame[a], frames)
    z[b[sel]] = z[a[sel]]
    new = Observations.from_arrays(obs.frame, obs.landmark, z, obs.n_frames, obs.n_landmarks)
    return dataclasses.replace(ds, observations=new)


def test_repeated_frames_are_found_and_left_out(lever):
    assert repeats.diagnose(lever).verdict == "none"
    bad = with_repeats(lever, [100, 250])
    r = repeats.diagnose(bad)
    assert r.verdict == "found" and r.frames.tolist() == [100, 250]
    assert "2 of 399 frame pairs" in r.describe() and "frames k+1 = 101, 251" in r.describe()
    m = twoframe.estimate(bad)
    assert m.n_frozen == 2 and not np.isin([100, 250], m.frame).any()


# --- two-view motion ------------------------------------------------------------------------------

def test_two_view_motion_matches_the_truth(lever):
    m = twoframe.estimate(lever)
    X = lever.camera.imu_T_cam
    T = lever.ground_truth.world_T_imu
    truth = (se3.inverse(X) @ se3.inverse(T[:-1]) @ T[1:] @ X)[m.frame]
    err = m.cam_t_cam - truth[:, :3, 3]
    sd = np.sqrt(np.diagonal(m.cov_theta_t, axis1=1, axis2=2))[:, 3:]
    assert abs(np.sum(m.cam_t_cam[:, 2]) / np.sum(truth[:, 2, 3]) - 1) < 0.002  # no scale bias
    robust = 1.4826 * np.median(np.abs(err / sd), axis=0)
    assert np.all((0.7 < robust) & (robust < 1.5)), robust  # its covariance is about right
    assert np.all(np.abs(m.sigma_px - 1.0) < 0.1)


# --- the command and the real files ---------------------------------------------------------------

@pytest.mark.slow
def test_doctor_cli_prints_one_line_per_check(lever, tmp_path, capsys):
    path = save_dataset(inverted_b(lever), tmp_path / "bad.npz")
    assert main(["doctor", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = ["extrinsic rotation: fine", "extrinsic translation: inverted", "velocity scale: fine", "noise: measured",
             "repeated frames: none", "velocity frame: ", "time: "]
    assert [next(i for i, line in enumerate(lines) if line.startswith(n)) for n in names] == list(range(1, 8))
    assert main(["run", str(path), "-q", "--mode", "predict", "--fix-extrinsic", "invert-translation"]) == 0
    assert "fix_extrinsic: invert-translation" in capsys.readouterr().out


@pytest.mark.slow
def test_real_files(real_doctor_report):
    """What each check says on the course files (docs/doctor.md); 0027.npz's translation is inverted."""
    a = real_doctor_report("0027.npz")
    print("\n".join(a.lines()))
    assert a.rotation.verdict == "fine" and a.translation.verdict == "inverted"
    assert a.translation.chi2_inverted < a.translation.limit < a.translation.chi2_given
    assert a.scale.verdict == "fine"
    assert np.all(np.abs(a.noise.sigma_v - 0.5) < 0.06) and np.all(np.abs(a.noise.sigma_w - 0.05) < 0.006)
    assert a.noise.pixel_drift and a.repeats.frames.size == 91
    b = real_doctor_report("03.npz")
    print("\n".join(b.lines()))
    assert b.rotation.verdict == "mirrored" and b.translation.verdict == "fine"
    assert b.scale.verdict == "scaled" and b.scale.ci_high < 0.98
    assert b.noise.pixel_drift and b.repeats.frames.size == 153


# --- velocity timing (beside the scale) -------------------------------------------------------------

# a drive that stops and turns: speed 1-12 m/s, so the timing is told apart from the lever arm
PROFILE = [[0, 2, 0], [5, 8, 0], [8, 8, 0.3], [14, 3, 0.3], [18, 3, -0.3], [24, 10, -0.3], [27, 10, 0], [32, 1, 0],
           [35, 6, 0.4], [40, 6, 0.4], [44, 12, 0], [50, 4, -0.4], [56, 4, -0.4], [60, 9, 0]]


@pytest.mark.slow
def test_velocity_timing_is_measured_and_leaves_the_lever_arm():
    """Velocities expressed in the body frame 0.1 s earlier (v_file = exp(0.1 w^) v): the fitted
    timing moves by -0.1 s and the translation stays fine."""
    from visslam.core import so3

    ds = generate(override(load_scenario(SCENARIO.parent / "kitti03_like.toml"), trajectory__profile=PROFILE,
                           trajectory__n_frames=570, camera__imu_t_cam_m=LEVER_ARM), seed=2)
    gt = ds.ground_truth
    noise_v = ds.linear_velocity_imu - gt.linear_velocity_imu
    late = dataclasses.replace(ds, linear_velocity_imu=np.einsum("fij,fj->fi", so3.exp(0.1 * gt.angular_velocity_imu),
                                                                 gt.linear_velocity_imu) + noise_v)
    base, shifted = scale.diagnose(ds), scale.diagnose(late)
    assert np.isfinite(base.delta_s) and abs(base.delta_s) < 3 * base.delta_sd
    assert abs(shifted.delta_s - base.delta_s + 0.1) < 3 * shifted.delta_sd
    assert "earlier (delta -0." in shifted.describe()
    assert translation.diagnose(late).verdict == "fine" and shifted.verdict == "fine"
