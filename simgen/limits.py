"""What one generation may cost: the budgets behind the scenario maxima.

Generation is linear in the number of frames N and its working memory is bounded per
block of frames (see :mod:`simgen.visibility`), so what limits a scenario is the size of
the whole it must hold: the landmarks of the world, the observations of the output, the
candidate pairs it must test (time), and for the dense course layout the (4, M, N)
``features`` array. The numbers below were measured on a 24 GB, 2-core machine (see
``docs/scenarios.md``, "Limits"); each is checked as early as it can be known:

- at parse time (:func:`check_scenario`): the expected number of landmarks, from the
  densities and an upper bound of the path length, and N for the dense layout;
- during generation (:func:`check_candidates`, :func:`check_observations`): the exact
  number of candidate pairs (right after the world is built, before any projection) and
  of observations (after each block of frames), so a scenario that cannot finish fails
  in seconds with one line instead of running out of memory.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from simgen.errors import ScenarioError

if TYPE_CHECKING:  # scenario.py imports this module
    from simgen.scenario import LandmarksConfig, Scenario

# dense features (4, M, N) float64 grow as N * M ~ N^2 (M ~ 5 N for KITTI-like tracks):
# 20000 frames write ~26 GB of raw features through deflate in about 2 minutes
DENSE_MAX_FRAMES = 20_000
# ~160 B per landmark at peak while the corridor is drawn and the KD-tree is built
# (19.8 million landmarks: 3.2 GB, 12 CPU s)
MAX_LANDMARKS = 20_000_000
# ~260 B per observation at peak (pairs, sort orders, noise, the dataset, the file):
# 23.3 million took 6.1 GB, 45 million 11 GB
MAX_OBSERVATIONS = 40_000_000
# candidate (frame, landmark) pairs within range: ~4 million per CPU second (~4 minutes)
MAX_CANDIDATES = 1_000_000_000


def path_length_bound(scenario: Scenario) -> float:
    """Upper bound in metres of the path the landmarks are placed along: the largest speed
    times the duration (at most ``world_laps`` laps of a closed path), plus the straight
    extensions at both ends."""
    t, lm = scenario.trajectory, scenario.landmarks
    speed = t.speed_mps
    if t.kind == "drive" and t.profile:
        speed = max(abs(row[1]) for row in t.profile)
    if t.kind == "helix":
        speed = math.hypot(t.speed_mps, t.climb_rate_mps)
    duration = (t.n_frames - 1 + 0.6) / t.rate_hz  # + the largest jitter at both ends
    driven = max(speed * duration, 1.0)
    if t.kind == "poses" and len(t.poses) >= 2:  # the table's path (a spline between rows is about as long)
        xyz = [row[1:4] for row in t.poses]
        driven = max(1.0, 1.1 * sum(math.dist(a, b) for a, b in zip(xyz[:-1], xyz[1:])))
    from simgen.trajectory import lap_length_m  # trajectory imports the scenario module

    lap = lap_length_m(t)
    if lap is not None:  # the world follows the first world_laps laps only
        driven = min(driven, lm.world_laps * lap)
    return driven + 2.0 * lm.extend_m


def canyon_area_per_m(lm: LandmarksConfig) -> float:
    """Upper bound of the sampled (not downward-facing) urban-canyon surface per metre of
    path: tops and walls of the largest buildings packed as tightly as the shortest ones
    and gaps allow, on both sides, plus the road strip."""
    L, D, H = lm.building_length_m[1], lm.building_depth_m[1], lm.building_height_m[1]
    per_building = L * D + 2.0 * (L + D) * H
    spacing = lm.building_length_m[0] + lm.building_gap_m[0]
    return 2.0 * per_building / spacing + 2.0 * lm.setback_m


def expected_landmarks(scenario: Scenario) -> dict[str, float]:
    """Expected number of landmarks of each random kind (mesh-file surface excluded: its
    area is known only once the file is loaded), keyed by the field that sets it."""
    lm = scenario.landmarks
    length = path_length_bound(scenario)
    out = {
        "landmarks.corridor_density_per_m": lm.corridor_density_per_m * length,
        "landmarks.far_density_per_m": lm.far_density_per_m * length,
        "landmarks.surface_density_per_m2": 0.0,
    }
    if lm.urban_canyon:
        out["landmarks.surface_density_per_m2"] = lm.surface_density_per_m2 * canyon_area_per_m(lm) * length
    return out


def main_landmark_key(scenario: Scenario) -> str:
    """The density field behind most of the scenario's landmarks (named in budget errors)."""
    parts = expected_landmarks(scenario)
    return max(parts, key=lambda k: parts[k])


def check_scenario(scenario: Scenario, for_file: bool = True) -> None:
    """Refuse (one :class:`ScenarioError` line naming the key) a scenario over a budget;
    ``for_file=False`` leaves out the limit of the dense file layout (nothing is written)."""
    src = scenario.source
    t = scenario.trajectory
    if for_file and scenario.output.layout == "dense" and t.n_frames > DENSE_MAX_FRAMES:
        raise ScenarioError(
            src,
            "trajectory.n_frames",
            f"at most {DENSE_MAX_FRAMES} frames with [output] layout = \"dense\" (the course's "
            f"features array (4, M, N) grows as N^2), got {t.n_frames}; set [output] layout = \"sparse\"",
        )
    parts = expected_landmarks(scenario)
    total = sum(parts.values()) + len(scenario.landmarks.points_m)
    if total > MAX_LANDMARKS:
        key = main_landmark_key(scenario)
        raise ScenarioError(
            src,
            key,
            f"the scenario places about {total:.3g} landmarks along up to "
            f"{path_length_bound(scenario) / 1000:.4g} km of path, more than the {MAX_LANDMARKS:.3g} "
            f"that fit in memory; lower this density, trajectory.n_frames or landmarks.extend_m",
        )


def check_mesh_landmarks(source: str, density_per_m2: float, area_m2: float) -> None:
    """Refuse a mesh whose sampled surface would exceed the landmark budget."""
    n = density_per_m2 * area_m2
    if n > MAX_LANDMARKS:
        raise ScenarioError(
            source,
            "landmarks.surface_density_per_m2",
            f"{density_per_m2:g} per m^2 on {area_m2:.4g} m^2 of scene mesh is about {n:.3g} landmarks, "
            f"more than the {MAX_LANDMARKS:.3g} that fit in memory",
        )


def check_candidates(scenario: Scenario, n_candidates: int) -> None:
    """Refuse a world whose visibility test would take too long (known before projecting)."""
    n_frames = scenario.trajectory.n_frames
    if n_candidates > MAX_CANDIDATES:
        raise ScenarioError(
            scenario.source,
            main_landmark_key(scenario),
            f"{n_candidates:.3g} (frame, landmark) pairs within range over {n_frames} frames "
            f"({n_candidates / max(n_frames, 1):.3g} per frame) exceed the {MAX_CANDIDATES:.3g} "
            "that can be tested in reasonable time; lower the landmark densities, "
            "camera.max_range_m / landmarks.far_max_range_m or trajectory.n_frames",
        )


def check_observations(source: str, n_observations: int, frames_done: int) -> None:
    """Refuse an output that would not fit in memory (checked after each block of frames)."""
    if n_observations > MAX_OBSERVATIONS:
        raise ScenarioError(
            source,
            "tracks.max_per_frame",
            f"{n_observations:.3g} observations after {frames_done} frames exceed the "
            f"{MAX_OBSERVATIONS:.3g} that fit in memory; cap the features per frame "
            "(tracks.max_per_frame), or lower the landmark densities or trajectory.n_frames",
        )
