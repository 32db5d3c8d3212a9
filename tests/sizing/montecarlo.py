"""Sizing cases of tests/test_consistency_montecarlo.py: the real filter, Monte Carlo studies."""

from __future__ import annotations

import functools
from unittest import mock

import numpy as np

from tests.sizing import Case, Measure, from_check, threshold

WORKERS = 1  # for the studies that need no monkeypatch (a patch lives in this process only)


@functools.cache
def study(path: str, mode: str, runs: int, poses: str, w_scale: float, v_scale: float, bug: str | None,
          variant: str = "ekf", velocity_frame: str = "body"):
    """The verdicts ``{quantity: ConsistencyCheck}`` of one study, ``bug`` naming a broken Jacobian."""
    from tests import test_consistency_montecarlo as T
    from visslam.eval.montecarlo import consistency_checks, run_montecarlo
    from visslam.filter.config import FilterConfig

    models = {"landmark": T.SignError(landmark=True), **{b: T.SignError(s) for b, s in T.POSE_BLOCKS.items()}}
    from visslam.filter.variants.inekf import RightInvariantEKF

    def inekf_sign(self, camera, state, slots, _original=RightInvariantEKF.observation_model):
        z_hat, H_pose, H_lm = _original(self, camera, state, slots)
        return z_hat, -H_pose, H_lm

    patch_inekf = mock.patch.object(RightInvariantEKF, "observation_model", inekf_sign) if bug == "inekf_pose" \
        else mock.patch.object(RightInvariantEKF, "observation_model", RightInvariantEKF.observation_model)
    with patch_inekf:
        v, _, chart = variant.partition(":")
        mc = run_montecarlo(path, runs, mode, FilterConfig(poses=poses, variant=v, landmark_chart=chart or "cartesian",
                                                           velocity_frame=velocity_frame,
                                                           observation_jacobians=models.get(bug)),
                            workers=WORKERS if bug is None else 1,
                            progress=False, w_scale=w_scale, v_scale=v_scale)
    return {c.quantity: c for c in consistency_checks(mc)} | {"_ate": float(np.mean(mc.ate_position_m))}


def mc_case(test: str, path, mode: str, runs: int, quantity: str, asserted: str, *,
            poses: str = "deadreckoning", w_scale: float = 1.0, v_scale: float = 1.0, bug: str | None = None,
            note: str = "", variant: str = "ekf:cartesian", velocity_frame: str = "body") -> Case:
    def measure(k: int) -> Measure:
        return from_check(study(str(path), mode, k * runs, poses, w_scale, v_scale, bug, variant,
                                velocity_frame)[quantity])
    return Case(test, (f"{quantity} ANEES" if quantity != "nis" else "NIS mean") + note, asserted, measure)


def cases() -> list[Case]:
    from tests import test_consistency_montecarlo as T

    out = [mc_case("test_mapping_with_true_poses_is_consistent", T.NEAR_FIELD, "mapping", T.MAPPING_RUNS, q,
                   "consistent", poses="truth") for q in ("landmark", "nis")]
    out += [mc_case("test_predict_with_matched_noise_is_consistent", T.PREDICT, "predict", T.PREDICT_RUNS, q,
                    "consistent") for q in ("pose", "position", "rotation")]
    out += [mc_case(f"test_mis_scaled_process_noise_is_caught[{w}]", T.PREDICT, "predict", T.PREDICT_RUNS,
                    "pose", expected, w_scale=w)
            for w, expected in ((0.1, "optimistic"), (10.0, "pessimistic"))]
    out += [mc_case("test_too_small_pixel_noise_is_caught", T.NEAR_FIELD, "mapping", T.PIXEL_NOISE_RUNS, q,
                    "optimistic", poses="truth", v_scale=0.1) for q in ("landmark", "nis")]
    out += [mc_case("test_standard_ekf_slam_is_optimistic_on_a_near_field_run", T.NEAR_FIELD_SLAM, "slam",
                    T.SLAM_RUNS, q, "optimistic") for q in ("pose", "position", "rotation")]
    out += [mc_case("test_invariant_ekf_slam_is_consistent_on_the_same_near_field_run", T.NEAR_FIELD_SLAM, "slam",
                    T.SLAM_RUNS, q, "consistent", variant="inekf") for q in ("pose", "position", "rotation")]
    out += [mc_case("test_default_filter_slam_is_consistent_on_the_same_near_field_run", T.NEAR_FIELD_SLAM, "slam",
                    T.SLAM_RUNS, q, "consistent", variant="inekf:inverse_depth") for q in ("pose", "position", "rotation")]
    out += [mc_case("test_companion_the_same_slam_with_all_noise_x0_01_is_consistent",
                    T.NEAR_FIELD_SLAM_LOW_NOISE, "slam", T.SLAM_RUNS, q, "consistent")
            for q in ("pose", "position", "rotation")]
    for block in T.POSE_BLOCKS:
        out += [mc_case(f"test_sign_error_in_a_pose_jacobian_block_is_caught[{block}]", T.NEAR_FIELD, "slam",
                        T.BROKEN_JACOBIAN_RUNS, q, "optimistic", bug=block) for q in ("pose", "nis")]
    out.append(mc_case("test_sign_error_in_the_landmark_jacobian_is_caught_in_mapping", T.NEAR_FIELD, "mapping",
                       T.BROKEN_JACOBIAN_RUNS, "landmark", "optimistic", poses="truth", bug="landmark"))
    out += [mc_case("test_sign_error_in_the_invariant_filter_jacobian_is_caught", T.NEAR_FIELD, "slam",
                    T.BROKEN_JACOBIAN_RUNS, q, "optimistic", bug="inekf_pose", variant="inekf") for q in ("pose", "nis")]
    from tests import test_consistency_variants as TV

    out += [mc_case(f"test_invariant_ekf_is_consistent_where_the_standard_ekf_is_optimistic[{v}]", TV.NEAR_FIELD,
                    "slam", TV.RUNS, q, expected, variant=v)
            for v, qs, expected in (("ekf", ("pose", "position"), "optimistic"),
                                    ("inekf", ("pose", "position", "rotation"), "consistent")) for q in qs]
    out += [mc_case("test_msckf_is_consistent_on_the_near_field_run", TV.NEAR_FIELD, "slam", TV.MSCKF_RUNS, q,
                    "consistent", variant="msckf:inverse_depth") for q in ("pose", "position", "rotation")]
    out += [mc_case("test_companion_msckf_with_process_noise_x0_1_is_caught", TV.NEAR_FIELD, "slam",
                    TV.MSCKF_COMPANION_RUNS, q, "optimistic", w_scale=0.1, variant="msckf:inverse_depth")
            for q in ("pose", "nis")]
    return out


def replaced_cases() -> list[Case]:
    """The test issue 8 replaced: SLAM on the 12 s near-field run asserted consistent with 30 runs."""
    from tests import test_consistency_montecarlo as T

    test = "(replaced) test_slam_with_matched_noise_pose_consistent_on_short_near_field_run"
    return [mc_case(test, T.NEAR_FIELD, "slam", 30, q, "consistent",
                    note="" if q == "pose" else " (not asserted)") for q in ("pose", "position", "rotation")]


def velocity_frame_cases() -> list[Case]:
    """tests/test_consistency_velocity_frame.py: level-frame velocities on a hilly near-field run."""
    from tests import test_consistency_velocity_frame as T

    path, runs = T.MC_HILLS, T.RUNS
    out = [mc_case("test_level_model_slam_is_consistent_on_hilly_level_data", path, "slam", runs, q, "consistent",
                   variant="inekf:inverse_depth", velocity_frame="level") for q in ("pose", "position", "rotation")]
    out += [mc_case("test_companion_the_body_model_on_the_same_data_is_caught", path, "slam", runs, q, "optimistic",
                    variant="inekf:inverse_depth", velocity_frame="body") for q in ("pose", "position")]

    def ate_ratio(k: int) -> Measure:
        body, lvl = (study(str(path), "slam", k * runs, "deadreckoning", 1.0, 1.0, None, "inekf:inverse_depth", f)["_ate"]
                     for f in ("body", "level"))
        return threshold(k * runs, body / lvl, lo=T.ATE_RATIO)

    out.append(Case("test_companion_the_body_model_on_the_same_data_is_caught", "mean ATE body / level", "inside",
                    ate_ratio))
    out += [mc_case("test_level_dead_reckoning_is_consistent_and_the_body_one_is_not", path, "predict", runs, q,
                    "consistent", velocity_frame="level") for q in ("pose", "position", "rotation")]
    out.append(mc_case("test_level_dead_reckoning_is_consistent_and_the_body_one_is_not", path, "predict", runs,
                       "position", "optimistic", velocity_frame="body", note=", body model"))
    return out
