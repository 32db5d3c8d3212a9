"""External trajectory files: TUM (``t x y z qx qy qz qw``) and KITTI odometry poses, times files.

- TUM: one pose per line, ``t x y z qx qy qz qw`` (time stamp, position, unit quaternion with
  the scalar last), as evo and the TUM RGB-D benchmark write them.
- KITTI odometry ``poses/XX.txt``: 12 numbers per line, the top 3x4 of the 4x4 pose row by row
  (``r11 r12 r13 tx r21 ... tz``), one line per frame, no time stamps.
- KITTI ``times.txt``: one time stamp (s) per line.

Lines that are empty or start with ``#`` are skipped; numbers are separated by white space or
commas. The kind of a pose file is told by its content (8 or 12 numbers per line), not by its
name. Every reader raises :class:`~visslam.errors.DatasetError` naming the file and the line.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from visslam.errors import DatasetError, one_line

PoseFileKind = Literal["tum", "kitti"]
NUMBERS_PER_LINE: dict[int, PoseFileKind] = {8: "tum", 12: "kitti"}
# A rotation read from text carries ~6-9 significant digits; beyond this it is not a rotation.
ROTATION_TOLERANCE = 1e-3
QUATERNION_NORM_TOLERANCE = 1e-2
_SEPARATORS = re.compile(r"[\s,]+")


@dataclass(frozen=True)
class PoseFile:
    """Poses read from a TUM or KITTI odometry file.

    Attributes
    ----------
    path : the file
    kind : "tum" or "kitti"
    world_T_body : (K, 4, 4) poses, rotation blocks projected onto SO(3)
    timestamps_s : (K,) time stamps of a TUM file; None for KITTI poses
    line_numbers : (K,) 1-based line of each pose in the file (for messages)
    """

    path: Path
    kind: PoseFileKind
    world_T_body: NDArray[np.float64]
    timestamps_s: NDArray[np.float64] | None
    line_numbers: NDArray[np.int64]

    @property
    def n_poses(self) -> int:
        return int(self.world_T_body.shape[0])


def _text(path: Path) -> str:
    """The file's text; DatasetError when it is missing, not a regular file or not text."""
    if path.is_dir():
        raise DatasetError(path, None, "is a directory, not a trajectory file")
    if not path.exists():
        raise DatasetError(path, None, "no such file")
    if not path.is_file():
        raise DatasetError(path, None, "not a regular file (a device, pipe or socket)")
    if not os.access(path, os.R_OK):
        raise DatasetError(path, None, "cannot be read (permission denied)")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DatasetError(path, None, f"cannot be read ({exc.strerror or exc})") from None
    if b"\x00" in raw:
        raise DatasetError(path, None, "is a binary file, not a text trajectory (TUM or KITTI poses)")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise DatasetError(path, None, "is not UTF-8 text (expected a TUM or KITTI poses file)") from None


def read_text(path: str | os.PathLike[str]) -> str:
    """The text of a file; DatasetError naming it when missing, not a regular file, binary or not UTF-8."""
    return _text(Path(path))


def numeric_lines(path: str | os.PathLike[str]) -> list[tuple[int, list[float]]]:
    """The data lines of a text file as numbers, with their 1-based line numbers.

    Returns
    -------
    list of ``(line_number, numbers)``; comment (``#``) and blank lines are left out

    Raises
    ------
    DatasetError
        naming the file and line when a field is not a number or not finite.
    """
    p = Path(path)
    out: list[tuple[int, list[float]]] = []
    for k, line in enumerate(_text(p).splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f for f in _SEPARATORS.split(s) if f]
        try:
            values = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_number(f))
            raise DatasetError(p, None, f"line {k}: {one_line(bad[:40])!r} is not a number") from None
        if not all(math.isfinite(v) for v in values):
            raise DatasetError(p, None, f"line {k}: has a non-finite value (NaN or Inf)")
        out.append((k, values))
    return out


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _kind(p: Path, lines: list[tuple[int, list[float]]]) -> PoseFileKind:
    """The file's kind from its first data line; every line must have the same count."""
    if not lines:
        raise DatasetError(p, None, "has no poses (empty, or comments only)")
    k0, first = lines[0]
    kind = NUMBERS_PER_LINE.get(len(first))
    if kind is None:
        raise DatasetError(p, None, f"line {k0}: {len(first)} numbers; a TUM line has 8 (t x y z qx qy qz qw), "
                                    "a KITTI poses line 12 (the top 3x4 of a 4x4 pose, row by row)")
    for k, values in lines:
        if len(values) != len(first):
            raise DatasetError(p, None, f"line {k}: {len(values)} numbers, but the file's first pose line "
                                        f"(line {k0}) has {len(first)} ({'TUM' if kind == 'tum' else 'KITTI poses'})")
    return kind


def _increasing(p: Path, t: NDArray, line_numbers: NDArray, what: str) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise DatasetError(p, None, f"line {line_numbers[j]}: {what} {t[j]:.9g} is not after the previous "
                                    f"line's {t[j - 1]:.9g} (time stamps must increase)")


def _tum_poses(p: Path, data: NDArray, line_numbers: NDArray) -> tuple[NDArray, NDArray]:
    """(K,) time stamps and (K, 4, 4) poses of TUM rows ``t x y z qx qy qz qw``."""
    norm = np.linalg.norm(data[:, 4:8], axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE)
    if bad.size:
        j = int(bad[0])
        raise DatasetError(p, None, f"line {line_numbers[j]}: quaternion (qx qy qz qw) has norm {norm[j]:.6g}, "
                                    "expected 1")
    _increasing(p, data[:, 0], line_numbers, "time stamp")
    T = np.tile(np.eye(4), (data.shape[0], 1, 1))
    T[:, :3, :3] = Rotation.from_quat(data[:, 4:8]).as_matrix()  # scalar-last, normalized
    T[:, :3, 3] = data[:, 1:4]
    return data[:, 0].copy(), T


def nearest_rotation(M: NDArray) -> NDArray[np.float64]:
    """The rotations nearest (Frobenius) to 3x3 matrices: ``U V'`` of ``M = U S V'``.

    Parameters
    ----------
    M : (..., 3, 3) with positive determinant

    Returns
    -------
    (..., 3, 3)
    """
    U, _, Vt = np.linalg.svd(M)
    return U @ Vt


def _kitti_poses(p: Path, data: NDArray, line_numbers: NDArray) -> NDArray:
    """(K, 4, 4) poses of KITTI rows (the top 3x4, row by row), rotations projected onto SO(3)."""
    T = np.tile(np.eye(4), (data.shape[0], 1, 1))
    T[:, :3, :] = data.reshape(-1, 3, 4)
    R = T[:, :3, :3]
    off = np.max(np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)), axis=(1, 2))
    bad = np.flatnonzero((off > ROTATION_TOLERANCE) | (np.linalg.det(R) <= 0))
    if bad.size:
        j = int(bad[0])
        raise DatasetError(p, None, f"line {line_numbers[j]}: the 3x3 block (numbers 1-3, 5-7, 9-11) is not a "
                                    f"rotation (|R'R - I| = {off[j]:.3g}, det {np.linalg.det(R[j]):.3g})")
    T[:, :3, :3] = nearest_rotation(R)
    return T


def read_pose_file(path: str | os.PathLike[str]) -> PoseFile:
    """Read a TUM or a KITTI odometry poses file, telling which by the numbers per line.

    Parameters
    ----------
    path : the file

    Returns
    -------
    PoseFile with ``world_T_body`` (K, 4, 4) (and ``timestamps_s`` (K,) for TUM)

    Raises
    ------
    DatasetError
        naming the file and line: missing or binary file, a field that is not a finite number,
        a line count other than 8 or 12 (or unlike the first line's), a quaternion that is not
        of unit norm, a 3x3 block that is not a rotation, time stamps that do not increase.
    """
    p = Path(path)
    lines = numeric_lines(p)
    kind = _kind(p, lines)
    line_numbers = np.array([k for k, _ in lines], dtype=np.int64)
    data = np.array([v for _, v in lines], dtype=np.float64)
    if kind == "tum":
        t, T = _tum_poses(p, data, line_numbers)
        return PoseFile(p, "tum", T, t, line_numbers)
    return PoseFile(p, "kitti", _kitti_poses(p, data, line_numbers), None, line_numbers)


def read_times_file(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """Read a KITTI ``times.txt``: one time stamp (s) per line, increasing.

    Returns
    -------
    (K,) time stamps

    Raises
    ------
    DatasetError
        naming the file and line: not one number per line, not finite, not increasing, empty.
    """
    p = Path(path)
    lines = numeric_lines(p)
    if not lines:
        raise DatasetError(p, None, "has no time stamps (empty, or comments only)")
    for k, values in lines:
        if len(values) != 1:
            raise DatasetError(p, None, f"line {k}: {len(values)} numbers, a times file has one time stamp per line")
    t = np.array([v[0] for _, v in lines], dtype=np.float64)
    _increasing(p, t, np.array([k for k, _ in lines]), "time stamp")
    return t
