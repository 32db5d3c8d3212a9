"""Grey levels: Lambertian surfaces under a fixed sun plus ambient light, a smooth sky, and
the camera's optional blur and sensor noise."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

SUN_WORLD = np.array([0.45, 0.25, 0.86]) / np.linalg.norm([0.45, 0.25, 0.86])  # towards the sun
AMBIENT = 0.45  # share of light that reaches faces turned away from the sun
SKY_HORIZON_GREY = 205.0
SKY_ZENITH_GREY = 150.0


def lambert(albedo: NDArray, cos_sun: NDArray) -> NDArray[np.float32]:
    """(P,) grey in [0, 255] of surface points of ``albedo`` (P,) whose seen side's normal makes
    ``cos_sun`` (P,) with the sun direction (negative: turned away, ambient light only)."""
    light = np.maximum(cos_sun, 0.0).astype(np.float32)
    light *= np.float32(255.0 * (1.0 - AMBIENT))
    light += np.float32(255.0 * AMBIENT)
    return light * albedo


def sky(dz: NDArray, length: NDArray) -> NDArray[np.float32]:
    """(P,) grey of the sky along world ray directions of z components (P,) and lengths (P,):
    brighter at the horizon."""
    elevation = np.clip(dz / length, 0.0, 1.0).astype(np.float32)
    return np.float32(SKY_HORIZON_GREY) + np.float32(SKY_ZENITH_GREY - SKY_HORIZON_GREY) * elevation


def finish(
    grey: NDArray, blur_sigma_px: float, noise_sigma_grey: float, rng: np.random.Generator | None
) -> NDArray[np.uint8]:
    """The 8-bit image of a rendered grey image (H, W): Gaussian blur (optics), then additive
    Gaussian noise (sensor; drawn from ``rng``), rounded and clipped to [0, 255]."""
    img = np.asarray(grey, dtype=np.float32)
    if blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), sigmaX=blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    if noise_sigma_grey > 0:
        if rng is None:
            raise ValueError("image noise needs a random Generator")
        img = img + rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise_sigma_grey)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
