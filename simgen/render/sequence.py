"""Render a scenario's frames into an image folder, frame by frame (memory flat in N).

The trajectory and world come from the same streams as ``simgen generate`` (the
``trajectory`` and ``map`` children of ``SeedSequence(seed)``, used by the same functions), so
the rendered poses are the dataset's ``gt_world_T_imu``. The renderer's own randomness comes
from further children that ``generate`` never spawns: image noise of frame ``k`` from
``SeedSequence(seed, spawn_key=(7, k))`` (so a frame looks the same whatever ``--frames``
range it is rendered in) and the default texture seed from child 8 of the world seed.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from simgen.generate import STREAMS, ground_truth_motion, stereo_camera, streams
from simgen.render import shade, texture
from simgen.render.frame import StereoRender, StereoRenderer
from simgen.render.raycast import Raycaster
from simgen.render.scene import RenderScene, scenario_scene
from simgen.render.shade import finish
from simgen.render.writer import FORMAT, write_frame, write_manifest
from simgen.scenario import Scenario
from simgen.world import build_world
from visslam.core.stereo import StereoCamera

NOISE_STREAM = STREAMS.index("render_noise")  # child 7: per-frame image noise
TEXTURE_STREAM = STREAMS.index("render_texture")  # child 8: default texture seed


@dataclass(frozen=True)
class RenderOptions:
    """Settings of a rendering.

    Attributes
    ----------
    noise_sigma_grey : std of additive Gaussian image noise (grey levels, 0 = none)
    blur_sigma_px : std of the Gaussian blur applied before the noise (px, 0 = none)
    texture_seed : seed of the procedural texture; None = derived from the world seed
    use_embree : None = embree if available, True = require, False = trimesh's intersector
    """

    noise_sigma_grey: float = 1.0
    blur_sigma_px: float = 0.6
    texture_seed: int | None = None
    use_embree: bool | None = None


@dataclass(frozen=True)
class Setup:
    """Everything a rendering needs, shared by all frames.

    Attributes
    ----------
    camera : the true rig of the scenario (``stereo_camera``, not the stored mirrored one)
    world_T_imu : (N, 4, 4) ground-truth poses (the dataset's ``gt_world_T_imu``)
    world_T_cam : (N, 4, 4) left camera poses ``world_T_imu @ imu_T_cam``
    timestamps_s : (N,) time stamps
    scene : the textured geometry
    caster : its ray caster
    texture_seed : the texture seed in use
    """

    camera: StereoCamera
    world_T_imu: NDArray[np.float64]
    world_T_cam: NDArray[np.float64]
    timestamps_s: NDArray[np.float64]
    scene: RenderScene
    caster: Raycaster
    texture_seed: int


def texture_seed_of(seed: int) -> int:
    """Default texture seed: an int63 from child ``TEXTURE_STREAM`` of ``SeedSequence(seed)``."""
    state = np.random.SeedSequence(seed, spawn_key=(TEXTURE_STREAM,)).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))


def noise_rng(seed: int, k: int) -> np.random.Generator:
    """The image-noise Generator of frame ``k`` (both images of the pair draw from it)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(NOISE_STREAM, k)))


def prepare(
    scenario: Scenario, seed: int, map_seed: int | None = None, options: RenderOptions = RenderOptions()
) -> Setup:
    """Trajectory, world and scene of ``scenario`` exactly as ``generate`` makes them."""
    rng = streams(seed, map_seed)
    t_s, world_T_imu = ground_truth_motion(scenario, rng["trajectory"])
    world = build_world(scenario, world_T_imu, rng["map"])
    camera = stereo_camera(scenario.camera)
    world_T_cam = world_T_imu @ camera.imu_T_cam
    scene = scenario_scene(scenario, world, world_T_cam)
    tex = options.texture_seed
    if tex is None:
        tex = texture_seed_of(seed if map_seed is None else map_seed)
    return Setup(
        camera=camera,
        world_T_imu=world_T_imu,
        world_T_cam=world_T_cam,
        timestamps_s=t_s,
        scene=scene,
        caster=Raycaster(scene, options.use_embree),
        texture_seed=int(tex),
    )


def renderer(setup: Setup, scenario: Scenario, threads: int = 1) -> StereoRenderer:
    """The :class:`StereoRenderer` of a scenario (close it, or use it as a context manager)."""
    c = scenario.camera
    return StereoRenderer(
        setup.caster, setup.camera.K, setup.camera.baseline_m, c.width_px, c.height_px, setup.texture_seed,
        threads,
    )


def render_frame(setup: Setup, scenario: Scenario, k: int, threads: int = 1) -> StereoRender:
    """The unprocessed pair of dataset frame ``k`` (one-off; :func:`render_to_dir` reuses one
    renderer for all frames)."""
    with renderer(setup, scenario, threads) as r:
        return r.render(setup.world_T_cam[k])


def final_images(
    pair: StereoRender, seed: int, k: int, options: RenderOptions
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The 8-bit left and right images of frame ``k``: blur, then noise from :func:`noise_rng`."""
    rng = noise_rng(seed, k)
    left = finish(pair.left, options.blur_sigma_px, options.noise_sigma_grey, rng)
    right = finish(pair.right, options.blur_sigma_px, options.noise_sigma_grey, rng)
    return left, right


def manifest(scenario: Scenario, seed: int, map_seed: int | None, setup: Setup, frames: tuple[int, int],
             options: RenderOptions) -> dict:
    """The ``render.json`` content."""
    c = scenario.camera
    return {
        "format": FORMAT,
        "scenario": scenario.source,
        "seed": int(seed),
        "map_seed": None if map_seed is None else int(map_seed),
        "width_px": int(c.width_px),
        "height_px": int(c.height_px),
        "K": setup.camera.K.tolist(),
        "baseline_m": float(setup.camera.baseline_m),
        "imu_T_cam": setup.camera.imu_T_cam.tolist(),
        "n_frames": int(setup.world_T_imu.shape[0]),
        "frames": [int(frames[0]), int(frames[1])],
        "depth": "float32 metres, 0 = no surface",
        "noise_sigma_grey": float(options.noise_sigma_grey),
        "blur_sigma_px": float(options.blur_sigma_px),
        "noise_stream": f"SeedSequence(seed, spawn_key=({NOISE_STREAM}, k)) for frame k",
        "texture_seed": int(setup.texture_seed),
        "texture_cells_m": list(texture.CELL_M),
        "sun_world": shade.SUN_WORLD.tolist(),
        "ground_z_m": setup.scene.ground_z_m,
        "ray_engine": setup.caster.engine,
        "timestamps_s": setup.timestamps_s[frames[0] : frames[1]].tolist(),
    }


def render_to_dir(
    scenario: Scenario,
    out_dir: Path,
    seed: int,
    *,
    map_seed: int | None = None,
    frames: tuple[int, int] | None = None,
    options: RenderOptions = RenderOptions(),
    setup: Setup | None = None,
    threads: int = 1,
    stereo: StereoRenderer | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Render frames ``[A, B)`` of ``scenario`` into ``out_dir``; ``render.json`` last, so its
    presence means every listed frame is on disk. Files of frame ``k`` are written on a
    background thread while frame ``k + 1`` renders on ``threads`` threads (or with the given
    ``stereo`` renderer of this setup, left open). Returns the manifest."""
    setup = setup or prepare(scenario, seed, map_seed, options)
    a, b = frames if frames is not None else (0, setup.world_T_imu.shape[0])
    for sub in ("left", "right", "depth"):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
    pending: list[Future] = []
    own = contextlib.nullcontext(stereo) if stereo is not None else renderer(setup, scenario, threads)
    with ThreadPoolExecutor(max_workers=1) as pool, own as rend:
        for k in range(a, b):
            pair = rend.render(setup.world_T_cam[k])
            left, right = final_images(pair, seed, k, options)
            while len(pending) >= 2:  # bound the frames held in memory
                pending.pop(0).result()
            pending.append(pool.submit(write_frame, out_dir, k, left, right, pair.depth_m))
            if progress is not None:
                progress(k - a + 1)
        for f in pending:
            f.result()
    m = manifest(scenario, seed, map_seed, setup, (a, b), options)
    write_manifest(out_dir, m)
    return m
