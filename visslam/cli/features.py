"""``visslam features FILE.npz [FILE.npz ...]``: feature-track statistics of course files side by
side (observations per frame, track length, disparity, |vL - vR|) and, where a file has ground
truth, its pixel errors against it (bias, robust sigma, tails, mismatch rate).

Typical use: the tracks of ``visslam track`` on rendered images, simgen's parametric tracks of
the same scenario and the real 03.npz in one table, with plots (``--plots DIR``) and one image
with its tracks drawn (``--images DIR --frame K``, the image folder of the first file)."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from visslam.cli import argtypes
from visslam.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("features", help="feature-track statistics of files side by side, pixel errors against truth",
                       description=__doc__.replace("``", ""))
    p.add_argument("files", nargs="+", type=argtypes.path, metavar="FILE.npz", help="course npz files (any kind)")
    p.add_argument("--labels", default=None, metavar="A,B,...", help="column names (default: the file names)")
    p.add_argument("--plots", type=argtypes.path, default=None, metavar="DIR",
                   help="write feature_errors.png, feature_tracks.png (and feature_image.png) here")
    p.add_argument("--images", type=argtypes.path, default=None, metavar="DIR",
                   help="image folder of the first file (simgen render or KITTI layout): draw its tracks")
    p.add_argument("--frame", type=argtypes.nonnegative_int, default=None, metavar="K",
                   help="frame of the first file to draw with --images (default: the middle one)")
    p.add_argument("--first-image", type=argtypes.nonnegative_int, default=0, metavar="A",
                   help="image number of the first file's frame 0 (the start of the --frames A:B it was "
                        "tracked with; default 0)")
    p.set_defaults(handler=run)


def _labels(args: argparse.Namespace) -> list[str]:
    if args.labels is None:
        names = [f.name for f in args.files]
        return names if len(set(names)) == len(names) else [str(f) for f in args.files]
    labels = [s.strip() for s in args.labels.split(",")]
    if len(labels) != len(args.files) or not all(labels):
        raise ConfigError(f"--labels: expected {len(args.files)} non-empty names, got {args.labels!r}")
    return labels


def _fmt(v: float, digits: int = 2) -> str:
    if v is None or not np.isfinite(v):
        return "-"
    return f"{v:.{digits}f}" if abs(v) < 1e6 else f"{v:.3g}"


def run(args: argparse.Namespace) -> int:
    from visslam.eval.pixel_errors import CHANNELS, pixel_errors
    from visslam.frontend.stats import feature_stats
    from visslam.io.npz import load_dataset

    labels = _labels(args)
    if args.frame is not None and args.images is None:
        raise ConfigError("--frame: needs --images DIR")
    if args.plots is not None:
        argtypes.check_can_create(args.plots, "--plots")
    if args.images is not None and args.plots is None:
        raise ConfigError("--images: needs --plots DIR (the image with its tracks is a plot)")
    datasets = [load_dataset(f) for f in args.files]
    if args.images is not None:  # the image to draw is checked before any output
        args.frame = _image_frame(args, datasets[0])
    stats = [feature_stats(d.observations) for d in datasets]
    errors = [pixel_errors(d) for d in datasets]
    rows: list[tuple[str, list[str]]] = [
        ("frames", [str(s.n_frames) for s in stats]),
        ("columns (tracks)", [str(s.n_columns) for s in stats]),
        ("observations", [str(s.n_observations) for s in stats]),
        ("obs/frame mean", [_fmt(s.per_frame_mean, 1) for s in stats]),
        ("obs/frame min-max", [f"{s.per_frame_min}-{s.per_frame_max}" for s in stats]),
        ("track length mean", [_fmt(s.length_mean, 1) for s in stats]),
        ("track length median", [_fmt(s.length_median, 1) for s in stats]),
        ("track length max", [str(s.length_max) for s in stats]),
        ("disparity median px", [_fmt(s.disparity_median_px) for s in stats]),
        ("disparity <= 0 %", [_fmt(100 * s.nonpositive_disparity_fraction) for s in stats]),
        ("|vL - vR| median px", [_fmt(s.row_diff_median_px) for s in stats]),
        ("|vL - vR| max px", [_fmt(s.row_diff_max_px) for s in stats]),
    ]
    summaries = [None if e is None else e.summary() for e in errors]
    if any(s is not None for s in summaries):
        def col(key: str, scale: float = 1.0, digits: int = 2) -> list[str]:
            return ["no truth" if s is None else _fmt(scale * s[key], digits) for s in summaries]

        rows.append(("mismatch % (> 3 px)", col("mismatch_rate", 100.0)))
        for age in (1, 5, 10):
            rows.append((f"  at track age {age}", ["no truth" if e is None else _fmt(100 * e.mismatch_rate_at(age))
                                                   for e in errors]))
        for ch in CHANNELS:
            rows.append((f"{ch} sigma px (inliers)", col(f"{ch}_robust_sigma_px")))
        for ch in CHANNELS:
            rows.append((f"{ch} bias px", col(f"{ch}_median_px")))
        for ch in CHANNELS:
            rows.append((f"{ch} |error| p99 px", col(f"{ch}_p99_px")))
    width = max(12, *(len(lab) for lab in labels))
    print(f"{'':<22}" + "".join(f"{lab:>{width + 2}}" for lab in labels))
    for name, values in rows:
        print(f"{name:<22}" + "".join(f"{v:>{width + 2}}" for v in values))
    if args.plots is not None:
        _plots(args, labels, datasets, stats, errors)
    return 0


def _plots(args, labels, datasets, stats, errors) -> None:
    from visslam.plot.features import pixel_error_figure, track_figure
    from visslam.plot.save import save_png

    written = []
    try:
        # a track's first observation defines a tracked file's truth: left out, as in the table
        with_truth = {lab: e.error_px[e.age > 0] for lab, e in zip(labels, errors) if e is not None}
        if with_truth:
            written.append(save_png(pixel_error_figure(with_truth, "pixel error against the truth"),
                                    args.plots / "feature_errors.png"))
        written.append(save_png(track_figure({lab: s.track_length for lab, s in zip(labels, stats)},
                                             {lab: s.disparity_px for lab, s in zip(labels, stats)},
                                             "track length and disparity"), args.plots / "feature_tracks.png"))
        if args.images is not None:
            fig = _image_figure(args, labels[0], datasets[0], errors[0])
            written.append(save_png(fig, args.plots / "feature_image.png"))
    except OSError as exc:
        raise ConfigError(f"--plots {args.plots}: cannot write the plots ({exc.strerror or exc})") from None
    for p in written:
        print(f"wrote {p}", file=sys.stderr)


def _image_frame(args, dataset) -> int:
    """The frame to draw (default the middle one), after checking that its image is there."""
    from visslam.frontend.images import check_files, open_folder

    k = dataset.n_frames // 2 if args.frame is None else args.frame
    if not 0 <= k < dataset.n_frames:
        raise ConfigError(f"--frame {k}: {args.files[0]} has frames 0..{dataset.n_frames - 1}")
    check_files(open_folder(args.images), range(args.first_image + k, args.first_image + k + 1))
    return k


def _image_figure(args, label, dataset, errors):
    from visslam.frontend.images import open_folder, read_grey
    from visslam.plot.features import tracks_on_image_figure

    obs = dataset.observations
    k = args.frame
    image = read_grey(open_folder(args.images).left_path(args.first_image + k))
    now = np.flatnonzero(obs.frame == k)
    history = []
    for j in obs.landmark[now]:
        rows = np.flatnonzero((obs.landmark == j) & (obs.frame <= k))
        history.append(obs.z_px[rows][:, :2])
    mismatch = None if errors is None else errors.mismatch()[now]
    return tracks_on_image_figure(image, history, mismatch, title=f"{label}, frame {k}")
