"""Read and write the course's npz files (formats A and B) with validation.

Reading streams the big ``features`` and ``gt_outlier`` arrays out of the zip in row
blocks and keeps only the observed entries, so a 13000-landmark file never needs its
1.3 GB dense copy; writing streams them the same way.
Writing goes to a temporary file in the target folder and is renamed into place, so a
crash never leaves a half-written file and never clobbers the old one.

Observations come in one of two layouts. ``dense`` is the course's ``features``
(4, M, N) array with -1 where unobserved (the real files); its size is M * N, and since
the number of columns M grows with N it is quadratic in the length of a sequence (about
1.6 TB at 100k KITTI-like frames). ``sparse`` (written by ``simgen`` for long sequences)
stores only the observations, sorted by frame then column, with no duplicate pair:

==============================  =========  ===========================================
key                             shape      meaning
==============================  =========  ===========================================
``obs_frame``                   (P,)       int64, frame k of each observation
``obs_column``                  (P,)       int64, landmark column j
``obs_z``                       (4, P)     float64 ``uL, vL, uR, vR`` pixels
``n_columns``                   ()         int64, M (columns may be unobserved)
``gt_obs_outlier``              (P,)       bool, ground truth: a mismatch (not ``gt_outlier``)
``gt_obs_features``             (4, P)     optional, the noise-free ``uL, vL, uR, vR`` (not
                                           ``gt_features``), like ``obs_z``
``gt_obs_jumped``               (P,)       optional, bool: a track jump (not ``gt_jumped``)
==============================  =========  ===========================================

Extra keys of generated files (all loadable with ``allow_pickle=False``):

==============================  =========  ===========================================
key                             shape      meaning
==============================  =========  ===========================================
``gt_world_T_imu``              (4, 4, N)  true IMU poses
``gt_landmarks``                (3, M)     true landmark positions (world)
``gt_linear_velocity``          (3, N)     true linear velocity (m/s), in ``gt_velocity_frame``
``gt_velocity_frame``           ()         str, optional: "level" when ``linear_velocity`` and
                                           ``gt_linear_velocity`` are in the heading-only frame
                                           (``[imu] velocity_frame``); absent = "body"
``gt_angular_velocity``         (3, N)     true body angular velocity (rad/s)
``gt_outlier``                  (M, N)     bool, observation replaced by a mismatch (dense)
``gt_features``                 (4, M, N)  optional (dense), the noise-free pixels of the observed
                                           entries, -1 elsewhere (``[track_errors]``: the error of an
                                           observation is ``features - gt_features``)
``gt_jumped``                   (M, N)     optional (dense), bool: the observation carries a track
                                           jump (its feature slid onto another point at or before
                                           this frame, ``[track_errors]``); a jumped observation is
                                           not an outlier in ``gt_outlier``'s sense (a random tuple)
``gt_bias_linear_velocity``     (3, N)     optional, bias added to linear_velocity
``gt_bias_angular_velocity``    (3, N)     optional, bias added to angular_velocity
``gt_imu_T_cam``                (4, 4)     optional, the true extrinsic when the file stores another
                                           (``[camera]`` stored-extrinsic quirks, calibration errors)
``gt_K``                        (3, 3)     optional, the true intrinsics when ``K`` is perturbed
                                           (``[camera] calibration_sigma_*``)
``gt_baseline_m``               ()         optional, the true baseline when ``b`` is perturbed
``gt_repeated_frames``          (R,)       optional, int64 frames k+1 whose features seen in k and k+1
                                           repeat frame k's pixels (``[camera]
                                           repeated_frame_fraction``)
``gt_velocity_scale``           ()         optional, ``s`` of ``linear_velocity = s v + bias + noise``
                                           (``[imu] velocity_scale``); absent = 1
``gt_angular_velocity_scale``   ()         optional, the same for ``angular_velocity`` (``[imu]
                                           angular_velocity_scale``); absent = 1
``gt_time_offset_s``            ()         optional, IMU clock offset: twist column k is the true
                                           twist at ``t_k + offset`` (``[imu] time_offset_s``);
                                           absent = 0
``gt_velocity_direction_offset_s`` ()       optional, ``linear_velocity`` is in the body frame of
                                           that many seconds later (``[imu]
                                           velocity_direction_offset_s``); absent = 0
``gt_bias_correlation_time_s``  ()         optional, correlation time T of the Gauss-Markov biases
                                           (``[imu] bias_correlation_time_s``); absent = random walk
``noise_sigma_linear_velocity`` (3,)       white noise sigma per sample (m/s)
``noise_sigma_angular_velocity`` (3,)      white noise sigma per sample (rad/s)
``noise_sigma_pixel``           (4,)       pixel noise sigma of uL, vL, uR, vR (px)
``noise_outlier_fraction``      ()         fraction of observations that are outliers
``scenario_toml``               ()         str, the scenario text that made the file
``seed``                        ()         int64, the seed it was made with
==============================  =========  ===========================================
"""

from __future__ import annotations

import os
import tokenize
import zipfile
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Literal

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera
from visslam.errors import DatasetError
from visslam.io.atomic import atomic_write
from visslam.io.dataset import Dataset, DatasetFormat, GroundTruth, NoiseParams, Observations, frozen_array

# Names of each format's keys; everything else in the files is identical.
FORMAT_KEYS: dict[str, dict[str, str]] = {
    "B": {"extrinsic": "imu_T_cam", "angular": "angular_velocity"},
    "A": {"extrinsic": "cam_T_imu", "angular": "rotational_velocity"},
}
Layout = Literal["dense", "sparse"]
LAYOUTS: tuple[str, ...] = ("dense", "sparse")  # how observations are stored (see the module doc)
_BLOCK_BYTES = 8 << 20  # features are streamed in blocks of about this size
# What a damaged member can raise while it is read (corrupt deflate stream, an encrypted or
# unknown-compression member, an unparsable or absurd npy header): all become one DatasetError.
_READ_ERRORS = (ValueError, OSError, zipfile.BadZipFile, EOFError, zlib.error, NotImplementedError, RuntimeError,
                SyntaxError, tokenize.TokenError, MemoryError, OverflowError)


def detect_format(keys: list[str] | set[str]) -> DatasetFormat | None:
    """"B" when ``imu_T_cam`` is present, "A" when ``cam_T_imu`` is, else None."""
    if "imu_T_cam" in keys:
        return "B"
    if "cam_T_imu" in keys:
        return "A"
    return None


class _Reader:
    """Typed, validated access to the members of one open npz file."""

    def __init__(self, path: Path, zf: zipfile.ZipFile) -> None:
        self.path = path
        self.zf = zf
        self.keys = {n[:-4] for n in zf.namelist() if n.endswith(".npy")}

    def error(self, key: str | None, message: str) -> DatasetError:
        return DatasetError(self.path, key, message)

    def _open(self, key: str) -> IO[bytes]:
        if key not in self.keys:
            raise self.error(key, "missing")
        try:
            return self.zf.open(key + ".npy")
        except _READ_ERRORS as exc:
            raise self.error(key, f"cannot be read ({type(exc).__name__}: {exc})") from None

    def check_size(self, key: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
        """Refuse a header that claims more data than the member holds (before allocating it)."""
        stored = self.zf.getinfo(key + ".npy").file_size
        claimed = int(np.prod(shape, dtype=object)) * dtype.itemsize
        if claimed > stored:
            raise self.error(key, f"header claims shape {tuple(shape)} ({claimed} bytes) but the member holds "
                                  f"{stored} bytes (damaged file)")

    def header(self, fh: IO[bytes], key: str) -> tuple[tuple[int, ...], bool, np.dtype]:
        try:
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise ValueError(f"unsupported npy version {version}")
        except _READ_ERRORS as exc:
            raise self.error(key, f"not a valid .npy member ({type(exc).__name__}: {exc})") from None
        if dtype.hasobject:
            raise self.error(key, "holds Python objects and would need allow_pickle=True; refused")
        return shape, fortran, dtype

    def array(self, key: str, shape: tuple[int, ...], kind: str = "f") -> NDArray:
        """Read ``key``, checking its shape (``-1`` = any) and dtype kind, finite if float."""
        with self._open(key) as fh:
            got, _, dtype = self.header(fh, key)
        self.check_shape(key, got, shape)  # before any data is read
        self.check_size(key, got, dtype)
        try:
            with self._open(key) as fh:
                a = np.lib.format.read_array(fh, allow_pickle=False)
        except _READ_ERRORS as exc:
            raise self.error(key, f"cannot be read ({type(exc).__name__}: {exc})") from None
        self.check_shape(key, a.shape, shape)
        if kind == "f" and a.dtype != np.float64:
            raise self.error(key, f"dtype {a.dtype}, expected float64")
        if kind == "b" and a.dtype != np.bool_:
            raise self.error(key, f"dtype {a.dtype}, expected bool")
        if kind == "i" and a.dtype.kind not in "iu":
            raise self.error(key, f"dtype {a.dtype}, expected an integer")
        if kind == "U" and a.dtype.kind != "U":
            raise self.error(key, f"dtype {a.dtype}, expected a unicode string")
        if kind == "f" and not np.all(np.isfinite(a)):
            raise self.error(key, "has non-finite values (NaN or Inf)")
        return a

    def check_shape(self, key: str, got: tuple[int, ...], want: tuple[int, ...]) -> None:
        if len(got) != len(want) or any(w != -1 and g != w for g, w in zip(got, want)):
            pretty = "(" + ", ".join("*" if w == -1 else str(w) for w in want) + ")"
            raise self.error(key, f"shape {tuple(got)}, expected {pretty}")

    def observations(self, n_frames: int) -> Observations:
        """The observations of either layout: dense ``features``, or sparse ``obs_*`` keys."""
        if "features" not in self.keys and "obs_frame" in self.keys:
            return self.sparse(n_frames)
        return self.features(n_frames)  # "missing" names ``features`` when neither is there

    def sparse(self, n_frames: int) -> Observations:
        """Read and check the sparse layout (``obs_frame``, ``obs_column``, ``obs_z``, ``n_columns``)."""
        M = int(self.array("n_columns", (), "i"))
        if M < 0:
            raise self.error("n_columns", f"must be >= 0, got {M}")
        frame = self.array("obs_frame", (-1,), "i").astype(np.int64)
        P = frame.shape[0]
        column = self.array("obs_column", (P,), "i").astype(np.int64)
        z = self.array("obs_z", (4, P))
        for key, a, n in (("obs_frame", frame, n_frames), ("obs_column", column, M)):
            bad = np.flatnonzero((a < 0) | (a >= n))
            if bad.size:
                raise self.error(key, f"row {bad[0]}: index {a[bad[0]]} outside [0, {n})")
        if P > 1:
            step = np.flatnonzero((np.diff(frame) < 0) | ((np.diff(frame) == 0) & (np.diff(column) <= 0)))
            if step.size:
                raise self.error("obs_column", f"row {step[0] + 1}: not sorted by frame then column, or a "
                                 "repeated (frame, column) pair")
        return Observations.from_arrays(frame, column, z.T, n_frames, M)

    def outlier_flags(self, obs: Observations) -> NDArray[np.bool_]:
        """(P,) ground-truth outlier flags aligned with ``obs``: ``gt_obs_outlier`` (sparse) or
        the observed entries of ``gt_outlier`` (M, N), streamed in row blocks."""
        if "gt_obs_outlier" in self.keys:
            return self.array("gt_obs_outlier", (len(obs),), "b")
        return self.at_observations("gt_outlier", obs, 1, np.dtype(np.bool_))[:, 0]

    def at_observations(self, key: str, obs: Observations, channels: int, dtype: np.dtype) -> NDArray:
        """(P, C) entries of the dense ``key`` ((M, N) when C = 1, else (C, M, N)) at the observed
        ``(landmark, frame)`` pairs of ``obs``, streamed in row blocks (never held whole)."""
        M, N = obs.n_landmarks, obs.n_frames
        want = (M, N) if channels == 1 else (channels, M, N)
        with self._open(key) as fh:
            shape, fortran, got = self.header(fh, key)
            self.check_shape(key, shape, want)
            if got != dtype:
                raise self.error(key, f"dtype {got}, expected {dtype}")
            self.check_size(key, shape, dtype)
            if fortran:  # rare: read it whole
                a = self.array(key, want, dtype.kind).reshape(channels, M, N)
                out = a[:, obs.landmark, obs.frame].T
            else:
                out = self._stream_at(fh, key, obs, channels, dtype)
        if dtype.kind == "f" and not np.all(np.isfinite(out)):
            raise self.error(key, "has non-finite values (NaN or Inf) at observed entries")
        return out

    def _stream_at(self, fh: IO[bytes], key: str, obs: Observations, channels: int, dtype: np.dtype) -> NDArray:
        M, N = obs.n_landmarks, obs.n_frames
        order = np.argsort(obs.landmark, kind="stable")
        lm, fr = obs.landmark[order], obs.frame[order]
        out = np.zeros((len(obs), channels), dtype=dtype)
        item = dtype.itemsize
        rows = max(1, _BLOCK_BYTES // max(1, N * item))
        try:
            for c in range(channels):
                for j0 in range(0, M, rows):
                    n = min(rows, M - j0)
                    buf = fh.read(n * N * item)
                    if len(buf) != n * N * item:
                        raise self.error(key, "truncated data")
                    block = np.frombuffer(buf, dtype=np.uint8 if dtype == np.bool_ else dtype).reshape(n, N)
                    s, e = np.searchsorted(lm, [j0, j0 + n])
                    v = block[lm[s:e] - j0, fr[s:e]]
                    out[order[s:e], c] = v != 0 if dtype == np.bool_ else v
        except DatasetError:
            raise
        except _READ_ERRORS as exc:
            raise self.error(key, f"cannot be read ({type(exc).__name__}: {exc})") from None
        return out

    def features(self, n_frames: int) -> Observations:
        """Stream ``features`` (4, M, N) into sparse observations."""
        key = "features"
        with self._open(key) as fh:
            shape, fortran, dtype = self.header(fh, key)
            if len(shape) != 3 or shape[0] != 4 or shape[2] != n_frames:
                self.check_shape(key, shape, (4, -1, n_frames))
            if dtype != np.float64:
                raise self.error(key, f"dtype {dtype}, expected float64")
            _, M, N = shape
            self.check_size(key, shape, dtype)
            try:
                if fortran:  # the header is consumed: read the data as it lies (column-major), whole
                    buf = fh.read(4 * M * N * 8)
                    if len(buf) != 4 * M * N * 8:
                        raise self.error(key, "truncated data")
                    a = np.frombuffer(buf, dtype=dtype).reshape((4, M, N), order="F")
                    blocks: Iterator[tuple[int, int, NDArray]] = ((c, 0, a[c]) for c in range(4))
                else:
                    blocks = self._row_blocks(fh, dtype, M, N)
                return self._sparsify(blocks, M, N)
            except DatasetError:
                raise
            except _READ_ERRORS as exc:
                raise self.error(key, f"cannot be read ({type(exc).__name__}: {exc})") from None

    def _row_blocks(self, fh: IO[bytes], dtype: np.dtype, M: int, N: int) -> Iterator[tuple[int, int, NDArray]]:
        rows = max(1, _BLOCK_BYTES // max(1, N * 8))
        for c in range(4):
            for j0 in range(0, M, rows):
                n = min(rows, M - j0)
                buf = fh.read(n * N * 8)
                if len(buf) != n * N * 8:
                    raise self.error("features", "truncated data")
                yield c, j0, np.frombuffer(buf, dtype=dtype).reshape(n, N)

    def _sparsify(self, blocks: Iterator[tuple[int, int, NDArray]], M: int, N: int) -> Observations:
        idx: list[NDArray] = []  # flat j * N + k of observed entries, from channel 0
        vals: list[list[NDArray]] = [[], [], [], []]
        masks0: dict[int, NDArray] = {}
        for c, j0, block in blocks:
            if not np.all(np.isfinite(block)):
                raise self.error("features", "has non-finite values (NaN or Inf)")
            observed = block != -1.0
            if c == 0:
                masks0[j0] = observed
                jj, kk = np.nonzero(observed)
                idx.append((jj + j0) * N + kk)
            elif not np.array_equal(observed, masks0[j0]):
                j, k = np.argwhere(observed != masks0[j0])[0]
                raise self.error("features", f"landmark {j + j0}, frame {k}: -1 in some of the "
                                 "four rows but not all (unobserved entries must be -1 in all four)")
            vals[c].append(block[observed])
        flat = np.concatenate(idx) if idx else np.zeros(0, np.int64)
        z = np.stack([np.concatenate(v) if v else np.zeros(0) for v in vals], axis=1)
        return Observations.from_arrays(flat % N, flat // N, z, N, M)


def load_dataset(path: str | os.PathLike[str]) -> Dataset:
    """Read and validate a course npz file of format A or B (plus ground truth if present).

    Raises
    ------
    DatasetError
        naming the file and key: missing file or key, not an npz, wrong shape or dtype,
        non-finite values, non-increasing timestamps, invalid ``K``, ``b <= 0``,
        non-rigid extrinsic, or a member that would need pickle.
    """
    p = Path(path)
    if p.is_dir():
        raise DatasetError(p, None, "is a directory, not an npz file")
    if not p.exists():
        raise DatasetError(p, None, "no such file")
    if not p.is_file():
        raise DatasetError(p, None, "not a regular file (a device, pipe or socket), not an npz file")
    if not os.access(p, os.R_OK):
        raise DatasetError(p, None, "cannot be read (permission denied)")
    if not zipfile.is_zipfile(p):
        raise DatasetError(p, None, "not an npz archive (not a zip file)")
    try:
        with zipfile.ZipFile(p) as zf:
            return _load(_Reader(p, zf))
    except zipfile.BadZipFile as exc:
        raise DatasetError(p, None, f"corrupt npz archive ({exc})") from None


# Magnitudes beyond which a value is refused (finite but absurd: the filter would overflow).
# Generous: KITTI-like data are 3-4 orders of magnitude below each.
LIMITS = {"time_stamps": 1e12, "time_step": 1e5, "linear_velocity": 1e4, "angular_velocity": 1e3,
          "K": 1e7, "b": 1e3, "translation": 1e5}


def _check_magnitude(r: _Reader, key: str, a: NDArray, limit: float, unit: str) -> None:
    big = float(np.max(np.abs(a))) if a.size else 0.0
    if big > limit:
        raise r.error(key, f"value {big:.3g} {unit} is out of range (|value| <= {limit:g})")


def _load(r: _Reader) -> Dataset:
    fmt = detect_format(r.keys)
    if fmt is None:
        raise r.error("imu_T_cam", "missing (and no 'cam_T_imu' either: neither format B nor A)")
    names = FORMAT_KEYS[fmt]
    t = r.array("time_stamps", (1, -1))[0]
    N = t.shape[0]
    if N < 1:
        raise r.error("time_stamps", "is empty")
    if N > 1 and not np.all(np.diff(t) > 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise r.error("time_stamps", f"not strictly increasing (at column {k + 1})")
    _check_magnitude(r, "time_stamps", t, LIMITS["time_stamps"], "s")
    _check_magnitude(r, "time_stamps", np.diff(t), LIMITS["time_step"], "s between frames")
    v = r.array("linear_velocity", (3, N))
    _check_magnitude(r, "linear_velocity", v, LIMITS["linear_velocity"], "m/s")
    w = r.array(names["angular"], (3, N))
    _check_magnitude(r, names["angular"], w, LIMITS["angular_velocity"], "rad/s")
    K = r.array("K", (3, 3))
    _check_intrinsics(r, K)
    _check_magnitude(r, "K", K, LIMITS["K"], "px")
    b = r.array("b", ())
    if not float(b) > 0:
        raise r.error("b", f"baseline must be > 0 m, got {float(b)}")
    _check_magnitude(r, "b", b, LIMITS["b"], "m")
    ext = r.array(names["extrinsic"], (4, 4))
    if not se3.is_rigid(ext):
        raise r.error(names["extrinsic"], "not a rigid transform (rotation must be orthonormal "
                      "with det +1, last row [0, 0, 0, 1])")
    _check_magnitude(r, names["extrinsic"], ext[:3, 3], LIMITS["translation"], "m (translation)")
    imu_T_cam = ext if fmt == "B" else se3.inverse(ext)
    obs = r.observations(N)
    return Dataset(
        timestamps_s=frozen_array(t),
        linear_velocity_imu=frozen_array(v.T),
        angular_velocity_imu=frozen_array(w.T),
        camera=StereoCamera(K=frozen_array(K), baseline_m=float(b), imu_T_cam=frozen_array(imu_T_cam)),
        observations=obs,
        format=fmt,
        path=str(r.path),
        ground_truth=_load_ground_truth(r, obs),
        noise=_load_noise(r),
        scenario_toml=str(r.array("scenario_toml", (), "U")) if "scenario_toml" in r.keys else None,
        seed=int(r.array("seed", (), "i")) if "seed" in r.keys else None,
    )


def _check_intrinsics(r: _Reader, K: NDArray, key: str = "K") -> None:
    if not (np.array_equal(K[2], [0.0, 0.0, 1.0]) and K[1, 0] == 0.0):
        raise r.error(key, "not an intrinsic matrix (must be upper triangular with last row [0, 0, 1])")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise r.error(key, f"focal lengths must be > 0, got fx={K[0, 0]}, fy={K[1, 1]}")
    if K[0, 1] != 0.0:
        raise r.error(key, f"skew {K[0, 1]} is not supported by the stereo model (must be 0)")


def _load_ground_truth(r: _Reader, obs: Observations) -> GroundTruth | None:
    if "gt_world_T_imu" not in r.keys:
        return None
    N, M = obs.n_frames, obs.n_landmarks
    T = np.moveaxis(r.array("gt_world_T_imu", (4, 4, N)), -1, 0)
    bad = [k for k in range(N) if not se3.is_rigid(T[k])]
    if bad:
        raise r.error("gt_world_T_imu", f"frame {bad[0]} is not a rigid transform")
    outlier = r.outlier_flags(obs)

    def optional(key: str) -> NDArray | None:
        return frozen_array(r.array(key, (3, N)).T) if key in r.keys else None

    return GroundTruth(
        world_T_imu=frozen_array(T),
        m_world=frozen_array(r.array("gt_landmarks", (3, M)).T),
        linear_velocity_imu=frozen_array(r.array("gt_linear_velocity", (3, N)).T),
        angular_velocity_imu=frozen_array(r.array("gt_angular_velocity", (3, N)).T),
        outlier=frozen_array(outlier, np.bool_),
        bias_linear_velocity=optional("gt_bias_linear_velocity"),
        bias_angular_velocity=optional("gt_bias_angular_velocity"),
        velocity_frame=_velocity_frame(r),
        imu_T_cam=_true_extrinsic(r),
        K=_true_intrinsics(r),
        repeated_frames=_repeated_frames(r, N),
        baseline_m=None if "gt_baseline_m" not in r.keys else _positive(r, "gt_baseline_m"),
        velocity_scale=_positive(r, "gt_velocity_scale"),
        angular_velocity_scale=_positive(r, "gt_angular_velocity_scale"),
        time_offset_s=_scalar(r, "gt_time_offset_s", 0.0),
        velocity_direction_offset_s=_scalar(r, "gt_velocity_direction_offset_s", 0.0),
        bias_correlation_time_s=_scalar(r, "gt_bias_correlation_time_s", 0.0, lo=0.0),
        z_px=_true_pixels(r, obs),
        jumped=_jump_flags(r, obs),
    )


def _true_pixels(r: _Reader, obs: Observations) -> NDArray | None:
    """(P, 4) noise-free pixels of the observations: ``gt_obs_features`` (4, P) or the observed
    entries of ``gt_features`` (4, M, N); None when the file has neither."""
    if "gt_obs_features" in r.keys:
        return frozen_array(r.array("gt_obs_features", (4, len(obs))).T)
    if "gt_features" in r.keys:
        return frozen_array(r.at_observations("gt_features", obs, 4, np.dtype(np.float64)))
    return None


def _jump_flags(r: _Reader, obs: Observations) -> NDArray | None:
    if "gt_obs_jumped" in r.keys:
        return frozen_array(r.array("gt_obs_jumped", (len(obs),), "b"), np.bool_)
    if "gt_jumped" in r.keys:
        return frozen_array(r.at_observations("gt_jumped", obs, 1, np.dtype(np.bool_))[:, 0], np.bool_)
    return None


def _true_extrinsic(r: _Reader) -> NDArray | None:
    if "gt_imu_T_cam" not in r.keys:
        return None
    X = r.array("gt_imu_T_cam", (4, 4))
    if not se3.is_rigid(X):
        raise r.error("gt_imu_T_cam", "is not a rigid transform")
    return frozen_array(X)


def _true_intrinsics(r: _Reader) -> NDArray | None:
    if "gt_K" not in r.keys:
        return None
    K = r.array("gt_K", (3, 3))
    _check_intrinsics(r, K, "gt_K")
    _check_magnitude(r, "gt_K", K, LIMITS["K"], "px")
    return frozen_array(K)


def _repeated_frames(r: _Reader, N: int) -> NDArray | None:
    if "gt_repeated_frames" not in r.keys:
        return None
    k = r.array("gt_repeated_frames", (-1,), "i").astype(np.int64)
    if k.size and (k.min() < 1 or k.max() > N - 1):
        raise r.error("gt_repeated_frames", f"frames must be in [1, {N - 1}], got {int(k.min())} .. {int(k.max())}")
    if np.any(np.diff(k) <= 0):
        raise r.error("gt_repeated_frames", "must be strictly increasing")
    return frozen_array(k, np.int64)


def _positive(r: _Reader, key: str) -> float:
    """A scale factor: absent = 1, else a finite number > 0."""
    if key not in r.keys:
        return 1.0
    s = float(r.array(key, ()))
    if not (np.isfinite(s) and s > 0):
        raise r.error(key, f"must be a finite number > 0, got {s}")
    return s


def _scalar(r: _Reader, key: str, absent: float, lo: float = -np.inf) -> float:
    """A finite scalar (>= ``lo``), ``absent`` when the key is missing."""
    if key not in r.keys:
        return absent
    x = float(r.array(key, ()))
    if not (np.isfinite(x) and x >= lo):
        raise r.error(key, f"must be a finite number{f' >= {lo:g}' if np.isfinite(lo) else ''}, got {x}")
    return x


def _velocity_frame(r: _Reader) -> str:
    if "gt_velocity_frame" not in r.keys:
        return "body"
    frame = str(r.array("gt_velocity_frame", (), "U"))
    if frame not in ("body", "level"):
        raise r.error("gt_velocity_frame", f"must be 'body' or 'level', got {frame!r}")
    return frame


def _load_noise(r: _Reader) -> NoiseParams | None:
    if "noise_sigma_pixel" not in r.keys:
        return None
    sig = {k: r.array(k, s) for k, s in [("noise_sigma_linear_velocity", (3,)),
                                         ("noise_sigma_angular_velocity", (3,)),
                                         ("noise_sigma_pixel", (4,))]}
    for k, s in sig.items():
        if np.any(s < 0):
            raise r.error(k, "noise sigma must be >= 0")
        _check_magnitude(r, k, s, 1e4 if k == "noise_sigma_pixel" else 1e2, "(noise sigma)")
    frac = float(r.array("noise_outlier_fraction", ())) if "noise_outlier_fraction" in r.keys else 0.0
    return NoiseParams(
        sigma_linear_velocity=frozen_array(sig["noise_sigma_linear_velocity"]),
        sigma_angular_velocity=frozen_array(sig["noise_sigma_angular_velocity"]),
        sigma_pixel=frozen_array(sig["noise_sigma_pixel"]),
        outlier_fraction=frac,
    )


# ---------------------------------------------------------------- writing

def save_dataset(dataset: Dataset, path: str | os.PathLike[str], format: DatasetFormat = "B",
                 compresslevel: int | None = 1, layout: Layout = "dense") -> Path:
    """Write ``dataset`` as a course npz of ``format`` ("B" default, or "A") atomically.

    With ``layout="dense"`` the file holds exactly the real files' keys, shapes and dtypes
    (``features`` (4, M, N)), plus the documented ground-truth and noise keys when the
    dataset has them; ``layout="sparse"`` replaces ``features`` and ``gt_outlier`` by the
    ``obs_*`` keys and ``gt_obs_outlier`` (size linear in the number of observations).
    The dense arrays are streamed in row blocks, never held whole. ``compresslevel`` is the
    deflate level, or None to store the members uncompressed (fastest to write and to read: the
    scratch input of ``montecarlo --command``). Returns the path written.
    """
    if format not in FORMAT_KEYS:
        raise ValueError(f"format must be 'A' or 'B', got {format!r}")
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    p = Path(path)
    names = FORMAT_KEYS[format]
    cam = dataset.camera
    dense = layout == "dense"
    members: dict[str, NDArray | Callable[[IO[bytes]], None]] = {
        "time_stamps": dataset.timestamps_s[None, :],
        "linear_velocity": dataset.linear_velocity_imu.T,
        names["angular"]: dataset.angular_velocity_imu.T,
        "K": cam.K,
        "b": np.array(cam.baseline_m, dtype=np.float64),
        names["extrinsic"]: cam.imu_T_cam if format == "B" else se3.inverse(cam.imu_T_cam),
    }
    gt = dataset.ground_truth
    obs = dataset.observations
    if gt is not None:
        members.update({
            "gt_world_T_imu": np.moveaxis(gt.world_T_imu, 0, -1),
            "gt_landmarks": gt.m_world.T,
            "gt_linear_velocity": gt.linear_velocity_imu.T,
            "gt_angular_velocity": gt.angular_velocity_imu.T,
        })
        if dense:
            members["gt_outlier"] = lambda fh: _write_dense(fh, obs, gt.outlier[:, None], False, np.bool_)
        else:
            members["gt_obs_outlier"] = gt.outlier
        if gt.z_px is not None:  # absent: no [track_errors] (files without it keep their bytes)
            if dense:
                members["gt_features"] = lambda fh: _write_dense(fh, obs, gt.z_px, -1.0, np.float64)
            else:
                members["gt_obs_features"] = gt.z_px.T
        if gt.jumped is not None:
            if dense:
                members["gt_jumped"] = lambda fh: _write_dense(fh, obs, gt.jumped[:, None], False, np.bool_)
            else:
                members["gt_obs_jumped"] = gt.jumped
        if gt.bias_linear_velocity is not None:
            members["gt_bias_linear_velocity"] = gt.bias_linear_velocity.T
        if gt.bias_angular_velocity is not None:
            members["gt_bias_angular_velocity"] = gt.bias_angular_velocity.T
        if gt.velocity_frame != "body":  # absent means body: body-frame files keep their bytes
            members["gt_velocity_frame"] = np.array(gt.velocity_frame, dtype=np.str_)
        if gt.imu_T_cam is not None:  # absent: the stored extrinsic is the true one
            members["gt_imu_T_cam"] = gt.imu_T_cam
        if gt.K is not None:  # absent: the stored K is the true one
            members["gt_K"] = gt.K
        if gt.baseline_m is not None:
            members["gt_baseline_m"] = np.array(gt.baseline_m, dtype=np.float64)
        if gt.repeated_frames is not None:
            members["gt_repeated_frames"] = gt.repeated_frames
        if gt.velocity_scale != 1.0:  # absent: 1
            members["gt_velocity_scale"] = np.array(gt.velocity_scale)
        if gt.angular_velocity_scale != 1.0:
            members["gt_angular_velocity_scale"] = np.array(gt.angular_velocity_scale)
        if gt.time_offset_s != 0.0:
            members["gt_time_offset_s"] = np.array(gt.time_offset_s)
        if gt.velocity_direction_offset_s != 0.0:
            members["gt_velocity_direction_offset_s"] = np.array(gt.velocity_direction_offset_s)
        if gt.bias_correlation_time_s != 0.0:
            members["gt_bias_correlation_time_s"] = np.array(gt.bias_correlation_time_s)
    if dataset.noise is not None:
        n = dataset.noise
        members.update({
            "noise_sigma_linear_velocity": n.sigma_linear_velocity,
            "noise_sigma_angular_velocity": n.sigma_angular_velocity,
            "noise_sigma_pixel": n.sigma_pixel,
            "noise_outlier_fraction": np.array(n.outlier_fraction, dtype=np.float64),
        })
    if dataset.scenario_toml is not None:
        members["scenario_toml"] = np.array(dataset.scenario_toml, dtype=np.str_)
    if dataset.seed is not None:
        members["seed"] = np.array(dataset.seed, dtype=np.int64)
    if dense:
        members["features"] = lambda fh: _write_features(fh, obs)
    else:
        members.update({
            "obs_frame": obs.frame,
            "obs_column": obs.landmark,
            "obs_z": obs.z_px.T,
            "n_columns": np.array(obs.n_landmarks, dtype=np.int64),
        })

    def write(raw) -> None:
        method = zipfile.ZIP_STORED if compresslevel is None else zipfile.ZIP_DEFLATED
        with zipfile.ZipFile(raw, "w", method, compresslevel=compresslevel) as zf:
            for key, a in members.items():
                with zf.open(_member(key + ".npy", compresslevel), "w", force_zip64=True) as fh:
                    if callable(a):
                        a(fh)
                    else:  # np.ascontiguousarray would turn 0-d arrays such as b into shape (1,)
                        np.lib.format.write_array(fh, np.array(a, order="C"), allow_pickle=False)

    return atomic_write(p, write)


def _member(name: str, compresslevel: int | None) -> zipfile.ZipInfo:
    """A deflated (stored: ``compresslevel`` None) zip member with a fixed time stamp, so the same
    dataset gives the same bytes whenever it is written (a name alone would stamp the current time)."""
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_STORED if compresslevel is None else zipfile.ZIP_DEFLATED
    info.external_attr = 0o600 << 16
    if hasattr(info, "compress_level"):  # Python 3.13+
        info.compress_level = compresslevel
    else:
        info._compresslevel = compresslevel  # noqa: SLF001 - the attribute ZipFile.open reads before 3.13
    return info


def _write_features(fh: IO[bytes], obs: Observations) -> None:
    """Stream the dense (4, M, N) ``features`` with -1 where unobserved."""
    _write_dense(fh, obs, obs.z_px, -1.0, np.float64)


def _write_dense(fh: IO[bytes], obs: Observations, values: NDArray, fill: object, dtype: type) -> None:
    """Stream the dense (C, M, N) array (C = ``values.shape[1]``, the leading axis dropped
    when C = 1) with ``values`` (P, C) at the observed entries and ``fill`` elsewhere, in
    landmark-row blocks, never holding all of it."""
    M, N, C = obs.n_landmarks, obs.n_frames, values.shape[1]
    itemsize = np.dtype(dtype).itemsize
    np.lib.format.write_array_header_1_0(
        fh, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
             "fortran_order": False, "shape": (C, M, N) if C > 1 else (M, N)})
    order = np.argsort(obs.landmark, kind="stable")
    lm, fr, v = obs.landmark[order], obs.frame[order], values[order]
    rows = max(1, _BLOCK_BYTES // max(1, N * itemsize))
    for c in range(C):
        for j0 in range(0, M, rows):
            n = min(rows, M - j0)
            s, e = np.searchsorted(lm, [j0, j0 + n])
            block = np.full((n, N), fill, dtype=dtype)
            block[lm[s:e] - j0, fr[s:e]] = v[s:e, c]
            fh.write(block.tobytes())
