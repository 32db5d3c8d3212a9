"""Hypothesis strategies for small scenarios and datasets (a fraction of a second each to generate).

``scenarios()`` draws scenario TOML texts of the installed generator (simgen's format): a short
drive (a loop or a random drive, both starting at the identity pose) through near-field landmarks (within ``max_range_m``
of the camera, disparity >= 10 px, where the stereo model is close to linear) with matched IMU
and pixel noise. Every drawn field is inside the generator's declared range; nothing read by a
filter (a default) depends on the ground truth. ``datasets()`` draws datasets generated from
them (one seed each). Both shrink towards the shortest, slowest, least noisy scenario.

Examples
--------
>>> from hypothesis import given
>>> from visslam.testing import strategies as vst
>>> @given(vst.scenarios(max_frames=40))
... def test_my_filter(scenario):
...     assert_consistent(my_filter, scenario, runs=20)
"""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import strategies as st

from visslam.testing.scenario_files import ScenarioText, generate_dataset

# trajectory kinds whose true pose 0 is the identity, where the course's filters start (figure8 is not)
KINDS = ("loop", "drive")


@dataclass(frozen=True)
class ScenarioRanges:
    """Bounds of the drawn scenarios (defaults: near field, a few seconds at 10 Hz)."""

    min_frames: int = 20
    max_frames: int = 60  # at 10 Hz
    speed_mps: tuple[float, float] = (2.0, 8.0)
    sigma_v: tuple[float, float] = (0.02, 0.1)  # m/s per axis
    sigma_w: tuple[float, float] = (0.002, 0.01)  # rad/s per axis
    sigma_px: tuple[float, float] = (0.5, 2.0)
    max_range_m: tuple[float, float] = (12.0, 20.0)
    max_per_frame: tuple[int, int] = (10, 30)


def _toml_list(values) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"


def scenario_text(seed: int, kind: str, n_frames: int, speed_mps: float, sigma_v: float, sigma_w: float,
                  sigma_px: float, max_range_m: float, max_per_frame: int) -> ScenarioText:
    """The TOML text of one small scenario (the fields :func:`scenarios` draws)."""
    shape = {"loop": "block_length_m = 40.0\nblock_width_m = 30.0\ncorner_radius_m = 8.0",
             "drive": "turn_rate_rps = 0.3\nturn_duration_s = 3.0\nmean_straight_s = 2.0\nstop_probability = 0.0"}[kind]
    text = f"""# drawn by visslam.testing.strategies.scenarios
seed = {seed}

[trajectory]
kind = "{kind}"
n_frames = {n_frames}
rate_hz = 10.0
speed_mps = {speed_mps:.6g}
{shape}

[landmarks]
corridor_density_per_m = 1.0
lateral_m = [3.0, 10.0]
height_m = [-1.0, 4.0]
extend_m = 20.0
occlusion = false

[camera]
max_range_m = {max_range_m:.6g}
min_disparity_px = 10.0
noise_sigma_px = {sigma_px:.6g}
outlier_fraction = 0.0

[imu]
noise_sigma_v = {_toml_list([sigma_v] * 3)}
noise_sigma_w = {_toml_list([sigma_w] * 3)}

[tracks]
max_length_frames = 30
dropout_probability = 0.0
max_per_frame = {max_per_frame}
"""
    name = f"{kind}_{n_frames}f_seed{seed}"
    return ScenarioText(text, name)


def _between(lo_hi: tuple[float, float]) -> st.SearchStrategy[float]:
    lo, hi = lo_hi
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def scenarios(*, min_frames: int | None = None, max_frames: int | None = None, kinds: tuple[str, ...] = KINDS,
              ranges: ScenarioRanges | None = None) -> st.SearchStrategy[ScenarioText]:
    """Small scenario texts (:class:`ScenarioText`, accepted wherever a scenario path is).

    Parameters
    ----------
    min_frames, max_frames : bounds of ``n_frames`` (override ``ranges``)
    kinds : trajectory kinds to draw from (shrinks towards the first)
    ranges : the other bounds (:class:`ScenarioRanges`)
    """
    r = ranges or ScenarioRanges()
    lo = r.min_frames if min_frames is None else min_frames
    hi = r.max_frames if max_frames is None else max_frames
    if not 2 <= lo <= hi:
        raise ValueError(f"need 2 <= min_frames <= max_frames, got {lo}, {hi}")
    return st.builds(
        scenario_text,
        seed=st.integers(0, 2**31 - 1),
        kind=st.sampled_from(kinds),
        n_frames=st.integers(lo, hi),
        speed_mps=_between(r.speed_mps),
        sigma_v=_between(r.sigma_v),
        sigma_w=_between(r.sigma_w),
        sigma_px=_between(r.sigma_px),
        max_range_m=_between(r.max_range_m),
        max_per_frame=st.integers(*r.max_per_frame),
    )


def datasets(scenario_strategy: st.SearchStrategy[ScenarioText] | None = None, *,
             generator: str | None = None) -> st.SearchStrategy:
    """Datasets (:class:`visslam.io.dataset.Dataset`, with ground truth) generated from drawn
    scenarios, each with a drawn seed (the map from the scenario's own seed)."""
    scen = scenarios() if scenario_strategy is None else scenario_strategy
    return st.builds(lambda s, seed: generate_dataset(s, seed, generator=generator),
                     scen, st.integers(0, 2**31 - 1))
