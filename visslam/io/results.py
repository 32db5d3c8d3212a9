"""Results files of a filter run: ``results.npz`` (every FilterResult field) and TUM text.

``results.npz`` keys are the :class:`~visslam.filter.result.FilterResult` field names with
the course's layouts for stacked poses (``world_T_imu`` (4, 4, N), ``pose_covariance``
(6, 6, N), ``m_world`` (3, M), ``landmark_covariance`` (3, 3, M)); ``info`` is stored as
two string arrays ``info_keys``/``info_values``. Everything loads with ``allow_pickle=False``.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import fields
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from visslam.core import se3
from visslam.errors import DatasetError
from visslam.filter.names import current_variant_info
from visslam.filter.result import RESULT_MODES, FilterResult
from visslam.io.atomic import atomic_write

# Fields stored with the stacking axis last, as in the course's (4, 4, N) pose arrays.
_STACK_LAST = {"world_T_imu", "pose_covariance", "m_world", "landmark_covariance"}
# Expected shapes in the file (N frames, M landmarks, Q NIS values; None = scalar) and dtype kind.
_SPEC: dict[str, tuple[tuple[str, ...] | None, str]] = {
    "timestamps_s": (("N",), "f"), "world_T_imu": (("4", "4", "N"), "f"), "pose_covariance": (("6", "6", "N"), "f"),
    "m_world": (("3", "M"), "f"), "landmark_covariance": (("3", "3", "M"), "f"), "landmark_initialized": (("M",), "b"),
    "n_updates": (("N",), "i"), "n_rejected": (("N",), "i"), "n_skipped": (("N",), "i"), "n_initialized": (("N",), "i"),
    "nis": (("Q",), "f"), "nis_frame": (("Q",), "i"), "nis_landmark": (("Q",), "i"), "frame_time_s": (("N",), "f"),
    "wall_time_s": (None, "f"), "landmark_chart_coordinates": (("M", "3"), "f"),
    "landmark_chart_covariance": (("M", "3", "3"), "f"), "landmark_anchors": (("M", "4", "4"), "f"),
    "landmark_init_frame": (("M",), "i"), "n_split": (("N",), "i"), "imu_T_cam": (("4", "4"), "f"),
}


def _check(p: Path, name: str, a: NDArray, sizes: dict[str, int]) -> None:
    """Shape and dtype of one member against :data:`_SPEC`, binding N, M, Q on first sight."""
    dims, kind = _SPEC[name]
    if kind == "f" and a.dtype.kind not in "fiu" or kind == "i" and a.dtype.kind not in "iu" \
            or kind == "b" and a.dtype.kind != "b":
        raise DatasetError(p, name, f"dtype {a.dtype}, expected {'a number' if kind == 'f' else 'an integer' if kind == 'i' else 'bool'}")
    if dims is None:
        if a.shape != ():
            raise DatasetError(p, name, f"shape {a.shape}, expected a scalar")
        return
    if a.ndim != len(dims):
        raise DatasetError(p, name, f"shape {a.shape}, expected ({', '.join(dims)})")
    for got, want in zip(a.shape, dims):
        if want.isdigit():
            ok = got == int(want)
        else:
            ok = sizes.setdefault(want, got) == got
        if not ok:
            raise DatasetError(p, name, f"shape {a.shape}, expected ({', '.join(dims)}) with "
                                        f"{', '.join(f'{k}={v}' for k, v in sizes.items())}")


# Fields a results file may lack (runs without them, older files).
_OPTIONAL = {"landmark_chart_coordinates", "landmark_chart_covariance", "landmark_anchors", "landmark_init_frame",
             "imu_T_cam", "n_split"}


def save_result(result: FilterResult, path: str | os.PathLike[str]) -> Path:
    """Write ``result`` to an npz file atomically; returns the path."""
    arrays: dict[str, NDArray] = {}
    for f in fields(result):
        value = getattr(result, f.name)
        if f.name == "info":
            arrays["info_keys"] = np.array(list(value.keys()), dtype=np.str_)
            arrays["info_values"] = np.array([str(v) for v in value.values()], dtype=np.str_)
        elif f.name == "mode":
            arrays["mode"] = np.array(value, dtype=np.str_)
        elif value is None:  # optional (chart data of SLAM runs)
            continue
        else:
            a = np.asarray(value)
            arrays[f.name] = np.moveaxis(a, 0, -1) if f.name in _STACK_LAST else a
    return atomic_write(Path(path), lambda fh: np.savez_compressed(fh, **arrays))


def load_result(path: str | os.PathLike[str]) -> FilterResult:
    """Read a results npz written by :func:`save_result`.

    Raises
    ------
    DatasetError
        naming the file and the missing or malformed key.
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetError(p, None, "no such file")
    if not zipfile.is_zipfile(p):
        raise DatasetError(p, None, "not an npz archive")
    kwargs: dict[str, object] = {}
    sizes: dict[str, int] = {}
    with np.load(p, allow_pickle=False) as z:
        for f in fields(FilterResult):
            if f.name == "info":
                keys = [str(k) for k in z["info_keys"]] if "info_keys" in z.files else []
                vals = [str(v) for v in z["info_values"]] if "info_values" in z.files else []
                kwargs["info"] = current_variant_info(dict(zip(keys, vals)))  # "iekf" files read as "inekf"
                continue
            if f.name not in z.files:
                if f.name in _OPTIONAL:
                    continue
                raise DatasetError(p, f.name, "missing (not a visslam results file?)")
            try:
                a = z[f.name]
            except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
                raise DatasetError(p, f.name, f"cannot be read ({exc})") from None
            if f.name in _SPEC:
                _check(p, f.name, a, sizes)
            if f.name in ("world_T_imu", "timestamps_s", "imu_T_cam") and not np.all(np.isfinite(a)):
                raise DatasetError(p, f.name, "has non-finite values (NaN or Inf)")
            if f.name == "imu_T_cam" and not se3.is_rigid(a):
                raise DatasetError(p, f.name, "is not a rigid transform (rotation block not orthonormal)")
            if f.name == "mode":
                if a.dtype.kind != "U" or a.shape != ():
                    raise DatasetError(p, "mode", f"must be a string, got dtype {a.dtype} shape {a.shape}")
                kwargs["mode"] = str(a)
                if kwargs["mode"] not in RESULT_MODES:
                    raise DatasetError(p, "mode", f"unknown mode '{a}' (expected one of {', '.join(RESULT_MODES)})")
            elif f.name == "wall_time_s":
                kwargs["wall_time_s"] = float(a)
            else:
                kwargs[f.name] = np.moveaxis(a, -1, 0) if f.name in _STACK_LAST else a
    return FilterResult(**kwargs)  # type: ignore[arg-type]


def save_tum(path: str | os.PathLike[str], timestamps_s: NDArray, world_T_imu: NDArray) -> Path:
    """Write a TUM trajectory (``t tx ty tz qx qy qz qw`` per line, readable by evo).

    Parameters
    ----------
    timestamps_s : (N,)
    world_T_imu : (N, 4, 4)
    """
    q_xyzw = Rotation.from_matrix(world_T_imu[:, :3, :3]).as_quat()  # scalar-last, as TUM
    rows = np.column_stack([timestamps_s, world_T_imu[:, :3, 3], q_xyzw])
    text = "\n".join(" ".join(f"{x:.9f}" for x in row) for row in rows) + "\n"
    return atomic_write(Path(path), lambda fh: fh.write(text.encode()))


def load_tum(path: str | os.PathLike[str]) -> tuple[NDArray, NDArray]:
    """Read a TUM file -> timestamps (N,) and world_T_imu (N, 4, 4)."""
    p = Path(path)
    try:
        data = np.loadtxt(p, comments="#", ndmin=2)
    except (OSError, ValueError) as exc:
        raise DatasetError(p, None, f"not a TUM trajectory ({exc})") from None
    if data.shape[1] != 8:
        raise DatasetError(p, None, f"TUM lines need 8 numbers, got {data.shape[1]}")
    T = np.tile(np.eye(4), (data.shape[0], 1, 1))
    T[:, :3, :3] = Rotation.from_quat(data[:, 4:8]).as_matrix()
    T[:, :3, 3] = data[:, 1:4]
    return data[:, 0], T
