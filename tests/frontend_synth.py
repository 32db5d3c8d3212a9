"""Synthetic images for the front-end tests: a band-limited periodic texture, shifted exactly.

The texture is white noise low-passed in the Fourier domain, so it is periodic and (to the
Gaussian's tail) band-limited: a shift by any real amount is a phase ramp, exact to floating
point, with no interpolation error. ``shifted(t, du, dv)(u, v) = t(u + du, v + dv)``: a point
at ``(u, v)`` of ``t`` appears at ``(u - du, v - dv)``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray


def spectrum(shape: tuple[int, int], seed: int, blur_px: float = 1.5) -> NDArray[np.complex128]:
    """Fourier transform (H, W) of a random texture blurred by a Gaussian of ``blur_px``."""
    H, W = shape
    rng = np.random.default_rng(seed)
    noise = rng.standard_normal((H, W))
    fy = np.fft.fftfreq(H)[:, None]
    fx = np.fft.fftfreq(W)[None, :]
    gauss = np.exp(-2.0 * (np.pi * blur_px) ** 2 * (fx ** 2 + fy ** 2))
    return np.fft.fft2(noise) * gauss


def shifted(spec: NDArray[np.complex128], du: float = 0.0, dv: float = 0.0, contrast: float = 30.0
            ) -> NDArray[np.uint8]:
    """The texture of ``spec`` sampled at ``(u + du, v + dv)``, as 8-bit grey (mean 128)."""
    H, W = spec.shape
    fy = np.fft.fftfreq(H)[:, None]
    fx = np.fft.fftfreq(W)[None, :]
    img = np.fft.ifft2(spec * np.exp(2j * np.pi * (fx * du + fy * dv))).real
    ref = np.fft.ifft2(spec).real  # the same scaling for every shift of one texture
    img = 128.0 + contrast * img / ref.std()
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def stereo_sequence(shape: tuple[int, int], seed: int, disparity_px: float, step_px: tuple[float, float],
                    n_frames: int) -> list[tuple[NDArray[np.uint8], NDArray[np.uint8]]]:
    """A fronto-parallel textured plane at one disparity, the camera moving sideways.

    Frame ``k``'s left image is the texture shifted by ``k * step``; its right image is the
    left one shifted by ``disparity_px`` (``uR = uL - d``).
    """
    spec = spectrum(shape, seed)
    out = []
    for k in range(n_frames):
        du, dv = k * step_px[0], k * step_px[1]
        out.append((shifted(spec, du, dv), shifted(spec, du + disparity_px, dv)))
    return out


def write_folder(root: Path, pairs: list[tuple[NDArray[np.uint8], NDArray[np.uint8]]], first: int = 0,
                 layout: tuple[str, str] = ("left", "right"), colour: bool = False,
                 manifest: dict | None = None, digits: int = 6) -> Path:
    """Write ``pairs`` as frames ``first, first + 1, ...`` in a folder layout (``left``/``right`` or KITTI's)."""
    for name in layout:
        (root / name).mkdir(parents=True, exist_ok=True)
    for i, (left, right) in enumerate(pairs):
        for name, img in zip(layout, (left, right)):
            out = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if colour else img
            cv2.imwrite(str(root / name / f"{first + i:0{digits}d}.png"), out)
    if manifest is not None:
        (root / "render.json").write_text(json.dumps(manifest))
    return root


FX_PX = 200.0  # focal length of small_dataset's camera
BASELINE_M = 0.5
DT_S = 0.1


def plane_depth_m(disparity_px: float) -> float:
    """Depth of the fronto-parallel plane that has ``disparity_px`` in small_dataset's rig."""
    return FX_PX * BASELINE_M / disparity_px


def small_dataset(n_frames: int, fmt: str = "B", truth: bool = False, shape: tuple[int, int] = (240, 320),
                  disparity_px: float = 6.0, step_px: float = 2.0):
    """A course dataset of ``n_frames`` that fits :func:`stereo_sequence` images of ``shape``: a plane
    at the depth of ``disparity_px``, the rig moving to the right by ``step_px`` of image motion per
    frame (IMU x forward, y left, z up; the camera looks along x). Its old features are one track.

    With ``truth``, ground truth (poses, twists, landmarks, outlier flags) and noise parameters as a
    generator writes them.
    """
    from visslam.core import se3
    from visslam.core.stereo import StereoCamera
    from visslam.io.dataset import Dataset, GroundTruth, NoiseParams, Observations, frozen_array

    H, W = shape
    K = np.array([[FX_PX, 0.0, (W - 1) / 2], [0.0, FX_PX, (H - 1) / 2], [0.0, 0.0, 1.0]])
    imu_T_cam = np.eye(4)  # optical x right, y down, z forward in the IMU's x forward, y left, z up
    imu_T_cam[:3, :3] = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    t = 1.0e9 + DT_S * np.arange(n_frames)
    speed = step_px * plane_depth_m(disparity_px) / FX_PX / DT_S
    v = np.tile([0.0, -speed, 0.0], (n_frames, 1))  # to the right
    w = np.zeros((n_frames, 3))
    old = Observations.from_arrays([0, 1], [0, 0], [[10.0, 10.0, 5.0, 10.0]] * 2, n_frames, 1)
    gt = noise = None
    if truth:
        T = np.stack([se3.exp(np.array([0.0, -speed * DT_S * k, 0.0, 0.0, 0.0, 0.0])) for k in range(n_frames)])
        gt = GroundTruth(world_T_imu=frozen_array(T), m_world=frozen_array([[20.0, 1.0, 0.0]]),
                         linear_velocity_imu=frozen_array(v), angular_velocity_imu=frozen_array(w),
                         outlier=frozen_array([False, True], np.bool_))
        noise = NoiseParams(sigma_linear_velocity=frozen_array([0.1] * 3),
                            sigma_angular_velocity=frozen_array([0.01] * 3),
                            sigma_pixel=frozen_array([0.5] * 4), outlier_fraction=0.5)
    return Dataset(timestamps_s=frozen_array(t), linear_velocity_imu=frozen_array(v),
                   angular_velocity_imu=frozen_array(w),
                   camera=StereoCamera(K=frozen_array(K), baseline_m=BASELINE_M, imu_T_cam=frozen_array(imu_T_cam)),
                   observations=old, format=fmt, ground_truth=gt, noise=noise,
                   scenario_toml="# test" if truth else None, seed=7 if truth else None)


def write_depth(root: Path, n_frames: int, shape: tuple[int, int], depth_m: float, first: int = 0) -> None:
    """``depth/NNNNNN.npz`` of a fronto-parallel plane at ``depth_m`` (the render layout)."""
    (root / "depth").mkdir(parents=True, exist_ok=True)
    for k in range(first, first + n_frames):
        np.savez_compressed(root / "depth" / f"{k:06d}.npz", depth_m=np.full(shape, depth_m, np.float32))


def driving_sequence(shape: tuple[int, int], seed: int, n_frames: int, speed: float = 0.01
                     ) -> list[tuple[NDArray[np.uint8], NDArray[np.uint8]]]:
    """A KITTI-sized stand-in for benchmarks (not for accuracy): the texture zooms about the
    principal point (forward motion) and the right image is shifted by a ground-plane-like
    disparity (a few px above the horizon, growing to 60 px at the bottom row)."""
    H, W = shape
    big = shifted(spectrum((2 * H, 2 * W), seed, blur_px=2.0))
    cx, cy = (W - 1) / 2, (H - 1) / 2
    u, v = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    disparity = 3.0 + 57.0 * np.clip((v - cy) / (H - 1 - cy), 0, 1)
    out = []
    for k in range(n_frames):
        s = 1.0 / (1.0 + speed * k)
        mx = (cx + (u - cx) * s + W / 2).astype(np.float32)
        my = (cy + (v - cy) * s + H / 2).astype(np.float32)
        left = cv2.remap(big, mx, my, cv2.INTER_LINEAR)
        right = cv2.remap(big, mx + (disparity * s).astype(np.float32), my, cv2.INTER_LINEAR)
        out.append((left, right))
    return out


if __name__ == "__main__":  # python tests/frontend_synth.py DIR N: DIR/ds.npz + DIR/img/, 1241 x 376
    import sys

    from visslam.io.npz import save_dataset

    root, n = Path(sys.argv[1]), int(sys.argv[2])
    save_dataset(small_dataset(n, shape=(376, 1241)), root / "ds.npz")  # only K must fit the images
    write_folder(root / "img", driving_sequence((376, 1241), 0, n))
    print(f"wrote {root / 'ds.npz'} and {root / 'img'}: visslam track {root / 'ds.npz'} {root / 'img'} --bench")
