"""The image folder of ``simgen render`` (the contract shared with ``visslam track``):

``DIR/render.json`` (manifest), ``DIR/left/NNNNNN.png`` and ``DIR/right/NNNNNN.png`` (8-bit
grey), ``DIR/depth/NNNNNN.npz`` (key ``depth_m``: float32 (H, W) left optical-axis depth in
metres, 0 = no surface). Every file is written atomically (temporary file, then rename), so a
half-written image never appears under its final name.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from visslam.errors import ConfigError
from visslam.io.atomic import atomic_write

FORMAT = "simgen-render/1"
MANIFEST = "render.json"
SUBDIRS = ("left", "right", "depth")


def frame_name(k: int) -> str:
    """File stem of dataset frame ``k``: 6 digits, 0-based."""
    return f"{k:06d}"


def check_output_dir(path: str | Path, overwrite: bool = False) -> Path:
    """Refuse before any work an ``-o`` that is a file, or a folder that already holds a
    rendering (unless ``overwrite``); returns the path."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"-o {path}: exists and is not a directory (the rendering is a folder)")
    if p.is_dir() and not overwrite:
        held = [n for n in (MANIFEST, *SUBDIRS) if (p / n).exists()]
        if held:
            raise ConfigError(
                f"-o {path}: already holds a rendering ({', '.join(held)}); "
                "choose a new folder or pass --overwrite"
            )
    return p


def png_bytes(image: NDArray[np.uint8]) -> bytes:
    """PNG encoding of an 8-bit grey image (H, W)."""
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(image))
    if not ok:
        raise OSError("PNG encoding failed")
    return buf.tobytes()


def depth_bytes(depth_m: NDArray) -> bytes:
    """``np.savez_compressed`` bytes holding ``depth_m`` (H, W) as float32."""
    buf = io.BytesIO()
    np.savez_compressed(buf, depth_m=np.asarray(depth_m, dtype=np.float32))
    return buf.getvalue()


def write_frame(
    out_dir: Path, k: int, left: NDArray[np.uint8], right: NDArray[np.uint8], depth_m: NDArray
) -> None:
    """Write frame ``k``'s three files atomically."""
    name = frame_name(k)
    for sub, data in (
        ("left", png_bytes(left)),
        ("right", png_bytes(right)),
        ("depth", depth_bytes(depth_m)),
    ):
        ext = "npz" if sub == "depth" else "png"
        atomic_write(out_dir / sub / f"{name}.{ext}", lambda fh, d=data: fh.write(d))


def write_manifest(out_dir: Path, manifest: dict) -> Path:
    """Write ``render.json`` atomically."""
    body = ",\n".join(f" {json.dumps(k)}: {json.dumps(v)}" for k, v in manifest.items())
    text = ("{\n" + body + "\n}\n").encode("utf-8")  # one key per line, matrices on one line
    return atomic_write(out_dir / MANIFEST, lambda fh: fh.write(text))


def read_depth(path: str | Path) -> NDArray[np.float32]:
    """The float32 (H, W) depth image of a ``depth/NNNNNN.npz`` file."""
    with np.load(path, allow_pickle=False) as z:
        return z["depth_m"]
