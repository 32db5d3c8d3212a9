"""Image folders the front end reads: layouts, file names per dataset frame, reading, checks.

Layouts (file ``k`` is dataset frame ``k``, 0-based, the ``time_stamps`` column):

- ``left/NNNNNN.png`` + ``right/NNNNNN.png`` (8-bit grey; ``simgen render`` writes it, with a
  ``render.json`` manifest and optional ``depth/NNNNNN.npz`` ground-truth depth maps)
- KITTI odometry: ``image_0/`` + ``image_1/`` (grey) or ``image_2/`` + ``image_3/`` (colour,
  converted to grey), files ``NNNNNN.png``
- KITTI raw: ``image_00/data/`` + ``image_01/data/`` (grey) or ``image_02/data/`` +
  ``image_03/data/`` (colour), files ``NNNNNNNNNN.png`` (10 digits)

Every problem is an :class:`ImageError` naming the file: a missing or unreadable image, a size
that differs from the first frame's, or a principal point outside the image.
"""

from __future__ import annotations

import json
import os
import time
import zipfile
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray

from visslam.errors import ImageError

# (name, left folder, right folder, digits, colour), in the order they are looked for
LAYOUTS: tuple[tuple[str, str, str, int, bool], ...] = (
    ("left/right", "left", "right", 6, False),
    ("KITTI image_0/image_1", "image_0", "image_1", 6, False),
    ("KITTI image_2/image_3", "image_2", "image_3", 6, True),
    ("KITTI raw image_00/image_01", "image_00/data", "image_01/data", 10, False),
    ("KITTI raw image_02/image_03", "image_02/data", "image_03/data", 10, True),
)
T = TypeVar("T")
MANIFEST = "render.json"
MANIFEST_FORMAT = "simgen-render/1"


@dataclass(frozen=True)
class ImageFolder:
    """A stereo image folder of one of the :data:`LAYOUTS`.

    Attributes
    ----------
    root : the folder given by the user
    layout : layout name, e.g. ``"left/right"``
    left_dir, right_dir : folders of the left and right images
    digits : digits of the frame number in file names
    colour : True when the images are colour (read as grey)
    depth_dir : ``depth/`` of a rendered folder when present, else None
    manifest : the parsed ``render.json`` when present, else None
    """

    root: Path
    layout: str
    left_dir: Path
    right_dir: Path
    digits: int
    colour: bool
    depth_dir: Path | None = None
    manifest: dict[str, Any] | None = None

    def left_path(self, k: int) -> Path:
        return self.left_dir / f"{k:0{self.digits}d}.png"

    def right_path(self, k: int) -> Path:
        return self.right_dir / f"{k:0{self.digits}d}.png"

    def depth_path(self, k: int) -> Path | None:
        return None if self.depth_dir is None else self.depth_dir / f"{k:0{self.digits}d}.npz"

    def frame_numbers(self) -> list[int]:
        """Frame numbers of the left images present, sorted."""
        out = []
        for p in self.left_dir.glob("*.png"):
            if len(p.stem) == self.digits and p.stem.isdigit():
                out.append(int(p.stem))
        return sorted(out)


def open_folder(root: str | os.PathLike[str]) -> ImageFolder:
    """Find the layout of ``root`` (see :data:`LAYOUTS`).

    Raises
    ------
    ImageError
        when ``root`` is not a folder or holds none of the layouts.
    """
    r = Path(root)
    if not r.exists():
        raise ImageError(f"{r}: no such image folder")
    if not r.is_dir():
        raise ImageError(f"{r}: not a folder (expected left/ + right/, or KITTI image_0/ + image_1/)")
    for name, left, right, digits, colour in LAYOUTS:
        if (r / left).is_dir() and (r / right).is_dir():
            depth = r / "depth" if name == "left/right" and (r / "depth").is_dir() else None
            manifest = read_manifest(r / MANIFEST) if (r / MANIFEST).exists() else None
            return ImageFolder(r, name, r / left, r / right, digits, colour, depth, manifest)
    raise ImageError(f"{r}: no stereo image folders found (expected left/ + right/, KITTI image_0/ + image_1/ "
                     "or image_2/ + image_3/)")


def read_manifest(path: Path) -> dict[str, Any]:
    """``render.json`` as a dict (checked to be a JSON object of the known format)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ImageError(f"{path}: not a readable JSON manifest ({exc})") from None
    if not isinstance(doc, dict):
        raise ImageError(f"{path}: expected a JSON object")
    fmt = doc.get("format")
    if fmt != MANIFEST_FORMAT:
        raise ImageError(f"{path}: format {fmt!r}, expected {MANIFEST_FORMAT!r}")
    return doc


def check_files(folder: ImageFolder, frames: range) -> None:
    """Every frame in ``frames`` has its left and right image (checked before any work).

    Raises
    ------
    ImageError
        naming the first missing file and how many are missing in all.
    """
    missing = [p for k in frames for p in (folder.left_path(k), folder.right_path(k)) if not p.is_file()]
    if missing:
        more = f" ({len(missing)} image files missing for frames {frames.start}..{frames.stop - 1})" \
            if len(missing) > 1 else ""
        hint = ""
        present = folder.frame_numbers()
        if present and (present[0] > frames.start or present[-1] < frames.stop - 1):
            hint = f"; the folder has frames {present[0]}..{present[-1]}: use --frames to pick a range"
        raise ImageError(f"{missing[0]}: no such image{more}{hint}")


def check_depth_files(folder: ImageFolder, frames: range) -> None:
    """Every frame in ``frames`` has its depth map (checked before any work).

    Raises
    ------
    ImageError
        naming the first missing file and how many are missing in all.
    """
    missing = [p for k in frames if (p := folder.depth_path(k)) is None or not p.is_file()]
    if missing:
        raise ImageError(f"{missing[0]}: no such depth map ({len(missing)} missing for frames "
                         f"{frames.start}..{frames.stop - 1}; remove depth/ to track without ground truth)")


def read_grey(path: Path, shape: tuple[int, int] | None = None) -> NDArray[np.uint8]:
    """An 8-bit grey image (colour is converted with OpenCV's BT.601 weights).

    Parameters
    ----------
    path : PNG (or any format OpenCV reads)
    shape : (H, W) it must have, or None

    Returns
    -------
    (H, W) uint8

    Raises
    ------
    ImageError
        naming the file: missing, unreadable (not an image, truncated) or of another size.
    """
    if not path.is_file():
        raise ImageError(f"{path}: no such image")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None or img.size == 0:
        reason = "permission denied" if not os.access(path, os.R_OK) else "not a readable image (damaged or not PNG)"
        raise ImageError(f"{path}: {reason}")
    if shape is not None and img.shape != tuple(shape):
        raise ImageError(f"{path}: size {img.shape[1]} x {img.shape[0]} px, expected {shape[1]} x {shape[0]} "
                         "(the first frame's size)")
    return img


def read_pair(folder: ImageFolder, k: int, shape: tuple[int, int] | None = None
              ) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Left and right grey images (H, W) of frame ``k``; the right one must have the left one's size."""
    left = read_grey(folder.left_path(k), shape)
    right = read_grey(folder.right_path(k), left.shape)
    return left, right


def read_depth(path: Path, shape: tuple[int, int]) -> NDArray[np.float32]:
    """A rendered depth map: key ``depth_m``, float32 (H, W) metres, 0 where no surface.

    Raises
    ------
    ImageError
        naming the file: missing, not an npz, no ``depth_m``, wrong shape or dtype, negative or NaN.
    """
    if not path.is_file():
        raise ImageError(f"{path}: no such depth map")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "depth_m" not in z.files:
                raise ImageError(f"{path}: key 'depth_m' missing")
            d = z["depth_m"]
    except ImageError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ImageError(f"{path}: not a readable depth npz ({type(exc).__name__}: {exc})") from None
    if d.shape != tuple(shape):
        raise ImageError(f"{path}: key 'depth_m' has shape {d.shape}, expected {tuple(shape)} (the image size)")
    if d.dtype.kind != "f":
        raise ImageError(f"{path}: key 'depth_m' has dtype {d.dtype}, expected float32")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ImageError(f"{path}: key 'depth_m' has NaN, Inf or negative values")
    return d.astype(np.float32, copy=False)


def check_camera(path: Path, shape: tuple[int, int], K: NDArray[np.float64],
                 manifest: dict[str, Any] | None = None) -> list[str]:
    """Check the image size against the intrinsics; return warnings (lines) for odd-looking ones.

    Parameters
    ----------
    path : the image the size is from (named in messages)
    shape : (H, W) image size
    K : (3, 3) the dataset's left intrinsics
    manifest : ``render.json``, whose size and ``K`` must agree with the images and the dataset

    Raises
    ------
    ImageError
        when the principal point lies outside the image (the images cannot belong to this K),
        or the manifest's size or ``K`` disagrees.
    """
    H, W = shape
    cx, cy = float(K[0, 2]), float(K[1, 2])
    if not (0 <= cx <= W - 1 and 0 <= cy <= H - 1):
        raise ImageError(f"{path}: size {W} x {H} px, but the dataset's principal point ({cx:.1f}, {cy:.1f}) "
                         "lies outside it: these images do not belong to this dataset's K")
    warnings = []
    if abs(cx - (W - 1) / 2) > 0.2 * W or abs(cy - (H - 1) / 2) > 0.2 * H:
        warnings.append(f"{path}: principal point ({cx:.1f}, {cy:.1f}) is far from the image centre "
                        f"({(W - 1) / 2:.1f}, {(H - 1) / 2:.1f}) for {W} x {H} px: check the images belong to K")
    if manifest is not None:
        size = (manifest.get("height_px"), manifest.get("width_px"))
        if None not in size and tuple(size) != (H, W):
            raise ImageError(f"{MANIFEST}: width_px x height_px {size[1]} x {size[0]} but the images are {W} x {H}")
        mK = manifest.get("K")
        if mK is not None:
            try:
                mK = np.asarray(mK, dtype=np.float64)
            except (TypeError, ValueError):
                raise ImageError(f"{MANIFEST}: 'K' is not a 3x3 list of numbers") from None
            if mK.shape != (3, 3) or not np.allclose(mK, K, rtol=1e-6, atol=1e-6):
                raise ImageError(f"{MANIFEST}: 'K' differs from the dataset's K (images rendered for another camera)")
    return warnings


def prefetch(read: Callable[[int], T], keys: Iterable[int], depth: int = 2) -> Iterator[tuple[T, float]]:
    """``read(k)`` for each key in order, run ahead in a background thread (OpenCV's decoding
    releases the GIL, so reading the next frame overlaps the work on this one).

    Yields ``(read(k), seconds it took)``; an exception of ``read(k)`` is raised when frame ``k``
    is reached, and stops the reading ahead.
    """
    def timed(k: int) -> tuple[T, float]:
        t0 = time.perf_counter()
        value = read(k)
        return value, time.perf_counter() - t0

    pending: deque[Future[tuple[T, float]]] = deque()
    it = iter(keys)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="visslam-read") as pool:
        try:
            for k in it:
                pending.append(pool.submit(timed, k))
                if len(pending) >= depth:
                    break
            while pending:
                result = pending.popleft().result()
                nxt = next(it, None)
                if nxt is not None:
                    pending.append(pool.submit(timed, nxt))
                yield result
        finally:
            for f in pending:
                f.cancel()
