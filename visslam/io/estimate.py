"""The interchange format for estimates of any filter ("bring your own filter"): npz or text.

See ``docs/estimate-format.md`` for the user's view (reference writers in numpy and C++).

npz (any name ending ``.npz``; every key but the first two optional, unknown keys ignored):

=========================  ==========  ==================================================
key                        shape       meaning
=========================  ==========  ==================================================
``time_stamps``            (N,)        s, strictly increasing (the dataset's frame times); the
                                       course's own (1, N) is read as (N,)
``world_T_imu``            (4, 4, N)   pose means, the course's layout
``pose_covariance``        (6, 6, N)   covariance of the pose error of the convention
``covariance_convention``  ()          str, one of :class:`CovarianceConvention`; absent = right
``m_world``                (3, M)      landmark means, column j = the dataset's column j,
                                       a NaN column = never mapped
``landmark_covariance``    (3, 3, M)   covariance of ``m_true - m`` (NaN where unmapped)
``nis``                    (Q,)        NIS of each accepted stereo update (4 dof each)
``gate_probability``       ()          the chi-square gate the NIS passed (absent: none)
=========================  ==========  ==================================================

Text (any other name): one line per pose, ``t x y z qx qy qz qw`` (TUM, unit quaternion with
the scalar last) optionally followed by the 21 numbers of the upper triangle of the 6x6 pose
covariance row by row (``c11 c12 .. c16 c22 .. c66``), 29 numbers in all; the convention in a
comment line ``# covariance_convention: NAME``. A TUM file of 8 numbers a line may take its
covariances from a sidecar ``NAME.cov.EXT`` beside it (``traj.txt`` -> ``traj.cov.txt``),
one line ``t c11 .. c66`` (22 numbers) per pose, the same time stamps.
Every reader error is one :class:`~visslam.errors.DatasetError` naming the file and key.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, replace
from enum import Enum
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from visslam.core import perturbation
from visslam.errors import DatasetError, one_line
from visslam.io.atomic import atomic_write
from visslam.io.trajectory_files import (QUATERNION_NORM_TOLERANCE, ROTATION_TOLERANCE, nearest_rotation,
                                        numeric_lines, read_text)


class CovarianceConvention(str, Enum):
    """What the pose covariance is the covariance of (``mu`` the mean, R and p its blocks).

    RIGHT : ``T_true = mu exp(xi^)``, ``xi = [v; w]`` (the harness's own; the default)
    LEFT : ``T_true = exp(xi^) mu``, ``xi = [v; w]``
    RIGHT_WV, LEFT_WV : the same with the twist ordered ``[w; v]``
    WORLD_POSITION_BODY_ROTATION : ``p_true = p + dp`` (world frame), ``R_true = R exp(dth^)``
        (body frame), error ``[dp; dth]``
    OPENVINS : the same error ordered ``[dth; dp]``, as OpenVINS' ``PoseJPL`` block (its JPL
        quaternion ``q_GtoI`` is updated ``q <- [dth / 2; 1] (x) q``, i.e.
        ``R_GtoI <- exp(-dth^) R_GtoI``, so ``world_R_imu <- world_R_imu exp(dth^)``;
        ``p_IinG <- p_IinG + dp``)
    """

    RIGHT = "right"
    LEFT = "left"
    RIGHT_WV = "right-wv"
    LEFT_WV = "left-wv"
    WORLD_POSITION_BODY_ROTATION = "position-world-rotation-body"
    OPENVINS = "openvins"


assert tuple(c.value for c in CovarianceConvention) == perturbation.CONVENTIONS
CONVENTION_KEY = "covariance_convention"
TEXT_CONVENTION_PREFIX = "# covariance_convention:"
TRIU = np.triu_indices(6)  # row-major upper triangle: (0,0) (0,1) .. (0,5) (1,1) .. (5,5)
N_TRIU = 21
TIME_MATCH_S = 1e-6  # sidecar and pose lines agree to the printed precision of a time stamp
SYMMETRY_TOLERANCE = 1e-3  # relative to max|P|: a Joseph-free (I - K H) P drifts ~1e-6; a layout slip is O(1)
PSD_TOLERANCE = 1e-9  # relative: smallest eigenvalue >= -tol * largest


@dataclass(frozen=True)
class Estimate:
    """The estimates of one run of any filter, in the course's stacked layout.

    Attributes
    ----------
    time_stamps : (N,) s
    world_T_imu : (4, 4, N) pose means
    pose_covariance : (6, 6, N) or None, covariance of the pose error of ``covariance_convention``
    covariance_convention : what ``pose_covariance`` is the covariance of
    m_world : (M, 3) or None, landmark means (a NaN row: never mapped)
    landmark_covariance : (M, 3, 3) or None, covariance of ``m_true - m``
    nis : (Q,) or None, NIS of each accepted 4-dof stereo update
    gate_probability : or None, the chi-square gate probability the accepted updates passed (the
        NIS test is then truncated at it); None: no gate
    """

    time_stamps: NDArray[np.float64]
    world_T_imu: NDArray[np.float64]
    pose_covariance: NDArray[np.float64] | None = None
    covariance_convention: CovarianceConvention = CovarianceConvention.RIGHT
    m_world: NDArray[np.float64] | None = None
    landmark_covariance: NDArray[np.float64] | None = None
    nis: NDArray[np.float64] | None = None
    gate_probability: float | None = None

    @property
    def n_poses(self) -> int:
        return int(self.time_stamps.shape[0])

    @property
    def poses(self) -> NDArray[np.float64]:
        """(N, 4, 4) the pose means stacked first (the toolkit's internal layout)."""
        return np.moveaxis(self.world_T_imu, -1, 0)

    @property
    def pose_covariances(self) -> NDArray[np.float64] | None:
        """(N, 6, 6) the pose covariances stacked first, or None."""
        return None if self.pose_covariance is None else np.moveaxis(self.pose_covariance, -1, 0)

    def to_right(self) -> Estimate:
        """The same estimate with its pose covariance in the harness's convention (``right``,
        ``T_true = mu exp(xi^)``, ``xi = [v; w]``): ``A P A'`` per pose (see
        :mod:`visslam.core.perturbation`)."""
        if self.pose_covariance is None or self.covariance_convention is CovarianceConvention.RIGHT:
            return replace(self, covariance_convention=CovarianceConvention.RIGHT)
        P = perturbation.covariance_to_right(self.covariance_convention.value, self.poses, self.pose_covariances)
        return replace(self, pose_covariance=np.moveaxis(P, 0, -1), covariance_convention=CovarianceConvention.RIGHT)

    in_harness_convention = to_right


def parse_convention(path: object, key: str, value: str) -> CovarianceConvention:
    """The convention named ``value``; a DatasetError naming the file and key otherwise."""
    try:
        return CovarianceConvention(value.strip())
    except ValueError:
        raise DatasetError(path, key, f"unknown convention {one_line(value)[:60]!r} (one of "
                                      f"{', '.join(c.value for c in CovarianceConvention)})") from None


# ---------------------------------------------------------------- validation

def _check_time(p: Path, key: str, t: NDArray) -> None:
    if t.size == 0:
        raise DatasetError(p, key, "has no time stamps (N = 0)")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        j = int(bad[0]) + 1
        raise DatasetError(p, key, f"entry {j}: {t[j]:.9g} is not after the previous {t[j - 1]:.9g} "
                                   "(time stamps must increase)")


def _checked_poses(p: Path, key: str, T: NDArray) -> NDArray:
    """(N, 4, 4) rigid poses, rotations projected onto SO(3); raises naming the first bad pose."""
    R = T[:, :3, :3]
    off = np.max(np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)), axis=(1, 2))
    det = np.linalg.det(R)
    bad = np.flatnonzero((off > ROTATION_TOLERANCE) | (det <= 0))
    if bad.size:
        j = int(bad[0])
        raise DatasetError(p, key, f"pose {j}: the rotation block is not a rotation (|R'R - I| = {off[j]:.3g}, "
                                   f"det {det[j]:.3g})")
    last = np.flatnonzero(np.any(T[:, 3, :] != [0.0, 0.0, 0.0, 1.0], axis=1))
    if last.size:
        raise DatasetError(p, key, f"pose {int(last[0])}: last row {T[last[0], 3].tolist()}, expected [0, 0, 0, 1]")
    out = T.copy()
    out[:, :3, :3] = nearest_rotation(R)
    return out


def _checked_covariances(p: Path, key: str, P: NDArray, what: str) -> NDArray:
    """(K, n, n) symmetric positive semi-definite covariances (symmetrized); raises naming the
    first bad one."""
    scale = np.maximum(np.max(np.abs(P), axis=(1, 2)), np.finfo(float).tiny)
    asym = np.max(np.abs(P - np.swapaxes(P, 1, 2)), axis=(1, 2)) / scale
    bad = np.flatnonzero(asym > SYMMETRY_TOLERANCE)
    if bad.size:
        raise DatasetError(p, key, f"{what} {int(bad[0])}: not symmetric (|P - P'| / max|P| = {asym[bad[0]]:.3g})")
    S = 0.5 * (P + np.swapaxes(P, 1, 2))
    lam = np.linalg.eigvalsh(S)
    bad = np.flatnonzero(lam[:, 0] < -PSD_TOLERANCE * np.maximum(lam[:, -1], 0.0))
    if bad.size:
        raise DatasetError(p, key, f"{what} {int(bad[0])}: not positive semi-definite (eigenvalue "
                                   f"{lam[bad[0], 0]:.3g})")
    return S


def _finite(p: Path, key: str, a: NDArray, allow_nan_columns: bool = False) -> None:
    """Refuse NaN/Inf; with ``allow_nan_columns`` a stack entry (last axis) may be all NaN."""
    ok = np.isfinite(a)
    if allow_nan_columns:
        nan_col = np.all(np.isnan(a), axis=tuple(range(a.ndim - 1)))  # per entry of the last axis (none: empty)
        ok = ok | nan_col
    if not np.all(ok):
        where = np.argwhere(~ok)[0]
        raise DatasetError(p, key, f"has a non-finite value at index {tuple(int(i) for i in where)}"
                                   + (" (only a whole column may be NaN: an unmapped landmark)" if allow_nan_columns
                                      else " (NaN or Inf)"))


def validate(est: Estimate, path: object = "<estimate>") -> Estimate:
    """``est`` checked (shapes, finite values, increasing time stamps, rigid poses, symmetric
    PSD covariances), rotations projected onto SO(3) and covariances symmetrized.

    Raises
    ------
    DatasetError
        naming ``path`` and the field.
    """
    p = Path(str(path))
    t = np.asarray(est.time_stamps, dtype=np.float64)
    if t.ndim != 1:
        raise DatasetError(p, "time_stamps", f"shape {t.shape}, expected (N,)")
    N = t.shape[0]
    _finite(p, "time_stamps", t)
    _check_time(p, "time_stamps", t)
    T = np.asarray(est.world_T_imu, dtype=np.float64)
    if T.shape != (4, 4, N):
        raise DatasetError(p, "world_T_imu", f"shape {T.shape}, expected (4, 4, N) with N = {N} (time_stamps)")
    _finite(p, "world_T_imu", T)
    T = np.moveaxis(_checked_poses(p, "world_T_imu", np.moveaxis(T, -1, 0)), 0, -1)
    P = est.pose_covariance
    if P is not None:
        P = np.asarray(P, dtype=np.float64)
        if P.shape != (6, 6, N):
            raise DatasetError(p, "pose_covariance", f"shape {P.shape}, expected (6, 6, N) with N = {N} (time_stamps)")
        _finite(p, "pose_covariance", P)
        P = np.moveaxis(_checked_covariances(p, "pose_covariance", np.moveaxis(P, -1, 0), "pose"), 0, -1)
    conv = est.covariance_convention
    if not isinstance(conv, CovarianceConvention):
        conv = parse_convention(p, CONVENTION_KEY, str(conv))
    m, C = est.m_world, est.landmark_covariance
    if C is not None and m is None:
        raise DatasetError(p, "landmark_covariance", "given without m_world")
    if m is not None:
        m = np.asarray(m, dtype=np.float64)
        if m.ndim != 2 or m.shape[1] != 3:
            raise DatasetError(p, "m_world", f"shape {m.shape}, expected (M, 3)")
        _finite(p, "m_world", m.T, allow_nan_columns=True)
    if C is not None:
        C = np.asarray(C, dtype=np.float64)
        M = m.shape[0]
        if C.shape != (M, 3, 3):
            raise DatasetError(p, "landmark_covariance", f"shape {C.shape}, expected (M, 3, 3) with M = {M} (m_world)")
        _finite(p, "landmark_covariance", np.moveaxis(C, 0, -1), allow_nan_columns=True)
        mapped = np.all(np.isfinite(m), axis=1)
        both = mapped == np.all(np.isfinite(C), axis=(1, 2))
        if not np.all(both):
            j = int(np.flatnonzero(~both)[0])
            raise DatasetError(p, "landmark_covariance", f"landmark {j}: NaN in one of m_world and "
                                                         "landmark_covariance but not in the other")
        C = C.copy()
        if mapped.any():
            C[mapped] = _checked_covariances(p, "landmark_covariance", C[mapped], "landmark")
    nis = est.nis
    if nis is not None:
        nis = np.asarray(nis, dtype=np.float64)
        if nis.ndim != 1:
            raise DatasetError(p, "nis", f"shape {nis.shape}, expected (Q,)")
        _finite(p, "nis", nis)
        if np.any(nis < 0):
            raise DatasetError(p, "nis", f"entry {int(np.flatnonzero(nis < 0)[0])}: negative (a NIS is >= 0)")
    g = est.gate_probability
    if g is not None:
        g = float(g)
        if not 0.0 < g <= 1.0:
            raise DatasetError(p, "gate_probability", f"must be in (0, 1], got {g}")
    return Estimate(t, T, P, conv, m, C, nis, g)


# ---------------------------------------------------------------- reading

def read_estimate(path: str | os.PathLike[str]) -> Estimate:
    """Read an estimate file: npz by its suffix ``.npz`` (or zip content), text otherwise.

    Returns
    -------
    Estimate, validated (see :func:`validate`), in the file's declared convention

    Raises
    ------
    DatasetError
        one line naming the file and the key (or line) at fault.
    """
    p = Path(path)
    if p.is_dir():
        raise DatasetError(p, None, "is a directory, not an estimate file")
    if not p.exists():
        raise DatasetError(p, None, "no such file")
    if p.suffix.lower() == ".npz" or (p.is_file() and zipfile.is_zipfile(p)):
        return _read_npz(p)
    return _read_text(p)


_NPZ_SHAPES = {"time_stamps": 1, "world_T_imu": 3, "pose_covariance": 3, "m_world": 2, "landmark_covariance": 3,
               "nis": 1, "gate_probability": 0}


def _read_npz(p: Path) -> Estimate:
    if not zipfile.is_zipfile(p):
        raise DatasetError(p, None, "not an npz archive")
    arrays: dict[str, NDArray] = {}
    try:
        with np.load(p, allow_pickle=False) as z:
            for key in ("time_stamps", "world_T_imu"):
                if key not in z.files:
                    raise DatasetError(p, key, "missing (an estimate file needs time_stamps and world_T_imu)")
            for key in (*_NPZ_SHAPES, CONVENTION_KEY):
                if key in z.files:
                    try:
                        arrays[key] = z[key]
                    except ValueError as exc:  # e.g. an object array: would need allow_pickle
                        raise DatasetError(p, key, f"cannot be read ({one_line(exc)})") from None
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise DatasetError(p, None, f"cannot be read ({one_line(exc)})") from None
    t = arrays["time_stamps"]
    if t.ndim == 2 and t.shape[0] == 1:  # the course's layout of time stamps, copied from the input
        arrays["time_stamps"] = t[0]
    for key, ndim in _NPZ_SHAPES.items():
        a = arrays.get(key)
        if a is None:
            continue
        if a.dtype.kind not in "fiu":
            raise DatasetError(p, key, f"dtype {a.dtype}, expected numbers")
        if a.ndim != ndim:
            raise DatasetError(p, key, f"shape {a.shape}, expected {ndim} axes")
    conv = CovarianceConvention.RIGHT
    if CONVENTION_KEY in arrays:
        c = arrays[CONVENTION_KEY]
        if c.dtype.kind not in "US" or c.shape != ():
            raise DatasetError(p, CONVENTION_KEY, f"must be a string, got dtype {c.dtype} shape {c.shape}")
        conv = parse_convention(p, CONVENTION_KEY, str(c.astype(str)))
    m, C = arrays.get("m_world"), arrays.get("landmark_covariance")
    if m is not None and m.shape[0] != 3:
        raise DatasetError(p, "m_world", f"shape {m.shape}, expected (3, M)")
    if C is not None and C.shape[:2] != (3, 3):
        raise DatasetError(p, "landmark_covariance", f"shape {C.shape}, expected (3, 3, M)")
    est = Estimate(
        time_stamps=arrays["time_stamps"], world_T_imu=arrays["world_T_imu"],
        pose_covariance=arrays.get("pose_covariance"), covariance_convention=conv,
        m_world=None if m is None else m.T, landmark_covariance=None if C is None else np.moveaxis(C, -1, 0),
        nis=arrays.get("nis"),
        gate_probability=float(arrays["gate_probability"]) if "gate_probability" in arrays else None)
    return validate(est, p)


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """The covariance sidecar of a text estimate: ``traj.txt`` -> ``traj.cov.txt``."""
    p = Path(path)
    return p.with_name(f"{p.stem}.cov{p.suffix}")


def _declared(p: Path) -> CovarianceConvention | None:
    """The convention of a ``# covariance_convention: NAME`` line, None when there is none."""
    found = None
    for k, line in enumerate(read_text(p).splitlines(), start=1):
        s = line.strip()
        if s.lower().startswith(TEXT_CONVENTION_PREFIX):
            c = parse_convention(p, f"line {k}: covariance_convention", s[len(TEXT_CONVENTION_PREFIX):])
            if found is not None and c is not found:
                raise DatasetError(p, f"line {k}: covariance_convention", f"'{c.value}' after '{found.value}'")
            found = c
    return found


def _rows(p: Path, counts: tuple[int, ...], what: str) -> tuple[NDArray, NDArray]:
    """(K, n) numbers of a text file whose lines all have one of ``counts`` numbers (the first
    line's), and their line numbers. Well-formed files take numpy's parser; any other goes
    through :func:`numeric_lines` for the message naming the line."""
    lines = [(k, s) for k, line in enumerate(read_text(p).splitlines(), start=1)
             if (s := line.strip()) and not s.startswith("#")]
    if lines:
        try:
            data = np.loadtxt([s for _, s in lines], ndmin=2)
        except ValueError:  # ragged, commas, a word: the slow path says where
            data = None
        if data is not None and data.shape[1] in counts and np.all(np.isfinite(data)):
            return data, np.array([k for k, _ in lines], dtype=np.int64)
    numbered = numeric_lines(p)
    if not numbered:
        raise DatasetError(p, None, f"has no {what} lines (empty, or comments only)")
    k0, first = numbered[0]
    if len(first) not in counts:
        raise DatasetError(p, None, f"line {k0}: {len(first)} numbers, expected "
                                    f"{' or '.join(str(c) for c in counts)} ({what})")
    for k, values in numbered:
        if len(values) != len(first):
            raise DatasetError(p, None, f"line {k}: {len(values)} numbers, but line {k0} has {len(first)}")
    return (np.array([v for _, v in numbered], dtype=np.float64),
            np.array([k for k, _ in numbered], dtype=np.int64))


def _unpack_triu(c: NDArray) -> NDArray:
    """(K, 21) upper triangles -> (K, 6, 6) symmetric matrices."""
    P = np.zeros((c.shape[0], 6, 6))
    P[:, TRIU[0], TRIU[1]] = c
    P[:, TRIU[1], TRIU[0]] = c
    return P


def _read_text(p: Path) -> Estimate:
    data, line_no = _rows(p, (8, 8 + N_TRIU), "pose: t x y z qx qy qz qw [+ 21 covariance numbers]")
    norm = np.linalg.norm(data[:, 4:8], axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE)
    if bad.size:
        raise DatasetError(p, None, f"line {line_no[bad[0]]}: quaternion (qx qy qz qw) has norm "
                                    f"{norm[bad[0]]:.6g}, expected 1")
    t = data[:, 0]
    steps = np.flatnonzero(np.diff(t) <= 0)
    if steps.size:
        j = int(steps[0]) + 1
        raise DatasetError(p, None, f"line {line_no[j]}: time stamp {t[j]:.9g} is not after the previous "
                                    f"line's {t[j - 1]:.9g} (time stamps must increase)")
    T = np.tile(np.eye(4), (t.size, 1, 1))
    T[:, :3, :3] = Rotation.from_quat(data[:, 4:8]).as_matrix()  # scalar-last, normalized
    T[:, :3, 3] = data[:, 1:4]
    conv = _declared(p)
    P = _unpack_triu(data[:, 8:]) if data.shape[1] > 8 else None
    side = sidecar_path(p)
    if P is None and side.is_file():
        P, side_conv = _read_sidecar(side, t)
        if conv is not None and side_conv is not None and conv is not side_conv:
            raise DatasetError(side, CONVENTION_KEY, f"'{side_conv.value}' but {p.name} declares '{conv.value}'")
        conv = conv or side_conv
    est = Estimate(t.copy(), np.moveaxis(T, 0, -1), None if P is None else np.moveaxis(P, 0, -1),
                   conv or CovarianceConvention.RIGHT)
    return validate(est, p)


def _read_sidecar(side: Path, t: NDArray) -> tuple[NDArray, CovarianceConvention | None]:
    data, line_no = _rows(side, (1 + N_TRIU,), "covariance: t c11 c12 .. c66")
    if data.shape[0] != t.size:
        raise DatasetError(side, None, f"{data.shape[0]} covariance lines for {t.size} poses")
    off = np.flatnonzero(np.abs(data[:, 0] - t) > TIME_MATCH_S)
    if off.size:
        j = int(off[0])
        raise DatasetError(side, None, f"line {line_no[j]}: time stamp {data[j, 0]:.9f} does not match the pose's "
                                       f"{t[j]:.9f}")
    return _unpack_triu(data[:, 1:]), _declared(side)


# ---------------------------------------------------------------- writing

def write_estimate(path: str | os.PathLike[str], estimate: Estimate) -> Path:
    """Write ``estimate`` atomically: npz for a ``.npz`` name, else the text form (29 numbers a
    line with a covariance, 8 without; landmarks and NIS only in npz). Returns the path."""
    p = Path(path)
    est = validate(estimate, p)
    if p.suffix.lower() == ".npz":
        arrays: dict[str, NDArray] = {"time_stamps": est.time_stamps, "world_T_imu": est.world_T_imu}
        if est.pose_covariance is not None:
            arrays["pose_covariance"] = est.pose_covariance
            arrays[CONVENTION_KEY] = np.array(est.covariance_convention.value)
        if est.m_world is not None:
            arrays["m_world"] = est.m_world.T
        if est.landmark_covariance is not None:
            arrays["landmark_covariance"] = np.moveaxis(est.landmark_covariance, 0, -1)
        if est.nis is not None:
            arrays["nis"] = est.nis
        if est.gate_probability is not None:
            arrays["gate_probability"] = np.array(est.gate_probability)
        return atomic_write(p, lambda fh: np.savez_compressed(fh, **arrays))
    if est.m_world is not None or est.nis is not None:
        raise ValueError(f"{p}: landmarks and NIS have no text form; write an .npz")
    T = est.poses
    q = Rotation.from_matrix(T[:, :3, :3]).as_quat()  # scalar-last, as TUM
    head = np.column_stack([est.time_stamps, T[:, :3, 3], q])
    lines = []
    if est.pose_covariance is not None:
        lines.append(f"{TEXT_CONVENTION_PREFIX} {est.covariance_convention.value}")
        cov = est.pose_covariances[:, TRIU[0], TRIU[1]]
    for k, row in enumerate(head):
        text = " ".join(f"{x:.9f}" for x in row)
        if est.pose_covariance is not None:
            text += " " + " ".join(f"{x:.17g}" for x in cov[k])
        lines.append(text)
    body = "\n".join(lines) + "\n"
    return atomic_write(p, lambda fh: fh.write(body.encode()))

