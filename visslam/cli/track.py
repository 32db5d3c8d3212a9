"""visslam track DATASET.npz IMAGES_DIR -o OUT.npz: stereo images -> course-format feature tracks.

Shi-Tomasi corners on the left image, the right match and temporal tracks by pyramidal
Lucas-Kanade, RANSAC on the fundamental matrix between consecutive left frames; writes the
dataset with its features replaced (docs/frontend.md). --bench prints per-frame timings.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from visslam.cli import argtypes
from visslam.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    from visslam.frontend.params import FrontendParams

    d = FrontendParams()
    p = sub.add_parser("track", help="stereo front end: images -> course-format feature tracks (OpenCV)",
                       description=__doc__)
    p.add_argument("file", metavar="DATASET.npz", help="course npz file whose frames the images show (format A or B)")
    p.add_argument("images", type=Path, metavar="IMAGES_DIR",
                   help="left/ + right/ (simgen render), or KITTI image_0/ + image_1/ or image_2/ + image_3/")
    p.add_argument("-o", "--out", "--output", dest="out", type=Path, default=None, metavar="OUT.npz",
                   help="write the dataset with the new features here (atomically); required unless --bench")
    p.add_argument("--frames", type=argtypes.frame_range, default=None, metavar="A:B",
                   help="track dataset frames A..B-1 only and write those (default: all, or the range of "
                        "render.json)")
    p.add_argument("--max-features", type=argtypes.positive_int, default=d.detect.max_features, metavar="N",
                   help=f"tracks per frame at most; new corners fill up to it (default {d.detect.max_features})")
    p.add_argument("--min-distance", type=argtypes.positive_float, default=d.detect.min_distance_px, metavar="PX",
                   help=f"least distance between corners and from existing tracks (default {d.detect.min_distance_px:g})")
    p.add_argument("--quality", type=argtypes.unit_interval, default=d.detect.quality, metavar="Q",
                   help=f"corner quality relative to the frame's best, in (0, 1] (default {d.detect.quality:g})")
    p.add_argument("--max-row-diff", type=argtypes.positive_float, default=d.stereo.max_row_diff_px, metavar="PX",
                   help=f"largest |vL - vR| of a right match (default {d.stereo.max_row_diff_px:g})")
    p.add_argument("--fb-threshold", type=argtypes.positive_float, default=d.fb_threshold_px, metavar="PX",
                   help="largest forward-backward (and left-right-left) round trip of a track "
                        f"(default {d.fb_threshold_px:g})")
    p.add_argument("--ransac-threshold", type=argtypes.positive_float, default=d.ransac.threshold_px, metavar="PX",
                   help=f"largest distance from the epipolar line (default {d.ransac.threshold_px:g})")
    p.add_argument("--min-track-length", type=argtypes.positive_int, default=d.min_track_length, metavar="K",
                   help="leave out tracks observed in fewer than K frames (default "
                        f"{d.min_track_length}, as in the real course files; 1 keeps all)")
    p.add_argument("--threads", type=argtypes.positive_int, default=1, metavar="N",
                   help="OpenCV threads (cv2.setNumThreads; default 1: fastest on a shared 2-core machine, "
                        "see docs/frontend.md)")
    p.add_argument("--bench", action="store_true",
                   help="print per-frame timings (median, 90th percentile, max; with and without reading "
                        "the images) and the load average")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=handle)


def params_from_args(args: argparse.Namespace):
    """FrontendParams with the flags given."""
    from visslam.frontend.params import FrontendParams

    d = FrontendParams()
    return replace(d, detect=replace(d.detect, max_features=args.max_features, min_distance_px=args.min_distance,
                                     quality=args.quality),
                   stereo=replace(d.stereo, max_row_diff_px=args.max_row_diff, back_threshold_px=args.fb_threshold),
                   fb_threshold_px=args.fb_threshold,
                   ransac=replace(d.ransac, threshold_px=args.ransac_threshold),
                   min_track_length=args.min_track_length)


def check_output(out: Path, dataset_path: Path) -> None:
    """Refuse an output path that cannot be written, or is the input, before any work."""
    if out.is_dir():
        raise ConfigError(f"-o {out}: is a directory (expected an output file name, e.g. tracks.npz)")
    if out.suffix.lower() != ".npz":
        raise ConfigError(f"-o {out}: the output is an npz file; name it *.npz")
    if out.exists() and dataset_path.exists() and os.path.samefile(out, dataset_path):
        raise ConfigError(f"-o {out}: is the input dataset; refusing to overwrite it")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigError(f"-o {out}: folder {parent} does not exist")
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        raise ConfigError(f"-o {out}: cannot write in {parent} ({exc.strerror or exc})") from None


def resolve_frames(arg: tuple[int, int | None] | None, n_frames: int, manifest: dict | None,
                   file: str) -> tuple[range, str]:
    """The dataset frames to track, and where the choice came from."""
    if manifest is not None:
        n = manifest.get("n_frames")
        if n is not None and n != n_frames:
            raise ConfigError(f"render.json: n_frames {n} but {file} has {n_frames} frames (images of another dataset?)")
    if arg is not None:
        start, stop = arg
        stop = n_frames if stop is None else stop
        source = "--frames"
    elif manifest is not None and isinstance(manifest.get("frames"), list) and len(manifest["frames"]) == 2:
        start, stop = (int(x) for x in manifest["frames"])
        source = "render.json"
    else:
        return range(n_frames), "all"
    if not 0 <= start < stop <= n_frames:
        raise ConfigError(f"{source}: frames {start}:{stop} are not within the dataset's 0:{n_frames}")
    return range(start, stop), source


def _percentiles(ms: np.ndarray) -> str:
    return f"median {np.median(ms):6.2f}  p90 {np.percentile(ms, 90):6.2f}  max {np.max(ms):7.2f}"


def bench_lines(result, read_s: np.ndarray, cpu_s: float, threads: int, load_before: tuple[float, float, float],
                shape: tuple[int, int]) -> list[str]:
    """The ``--bench`` table: ms per frame of the front end, of reading, and of both (wall clock),
    and the CPU time of all threads (what a frame costs whatever else the machine runs)."""
    work = 1e3 * result.step_time_s
    wall = work + 1e3 * result.wait_time_s
    load_after = os.getloadavg()
    H, W = shape
    n = len(work)
    return [
        f"bench: {n} frames of {W} x {H} px, cv2.setNumThreads({threads}), {os.cpu_count()} cores, "
        f"load average {load_before[0]:.2f} before, {load_after[0]:.2f} after (1 min)",
        f"  front end, images in memory   {_percentiles(work)}  ms/frame",
        f"  reading one pair (PNG decode) {_percentiles(1e3 * read_s)}  ms/pair, in a reader thread",
        f"  with I/O (wall clock)         {_percentiles(wall)}  ms/frame, {wall.sum() / 1e3:.2f} s in all",
        f"  CPU, main thread (front end)  {_percentiles(1e3 * result.step_cpu_s)}  ms/frame",
        f"  CPU, all threads, with I/O    mean {1e3 * cpu_s / max(n, 1):6.2f}  ms/frame",
    ]


def summary_lines(result, n_frames: int) -> list[str]:
    """Tracks, observations per frame, track lengths, RANSAC and the losses."""
    from visslam.frontend.stats import feature_stats

    obs = result.observations
    s = feature_stats(obs)
    st = result.stats
    models = [x.model for x in st[1:]]
    fallback = sum(m != "fundamental" for m in models)
    lost = {k: sum(getattr(x, k) for x in st) for k in ("lost_flow", "lost_ransac", "lost_stereo")}
    return [
        f"tracked {n_frames} frames: {obs.n_landmarks} tracks, {len(obs)} observations, per frame "
        f"{s.per_frame_mean:.1f} (min {s.per_frame_min}, max {s.per_frame_max}); track length mean "
        f"{s.length_mean:.1f}, median {s.length_median:g}, max {s.length_max}",
        f"disparity median {s.disparity_median_px:.2f} px; |vL - vR| median {s.row_diff_median_px:.3f} px",
        f"tracks ended: {lost['lost_flow']} by the flow / forward-backward check, {lost['lost_ransac']} by RANSAC, "
        f"{lost['lost_stereo']} without a right match; RANSAC fell back on {fallback} of {len(models)} frame pairs",
        f"left out: {result.n_short} tracks shorter than the minimum length ({result.n_short_observations} "
        "observations)",
        f"time: front end median {1e3 * statistics.median(result.step_time_s):.2f} ms/frame, with I/O median "
        f"{1e3 * statistics.median(result.step_time_s + result.wait_time_s):.2f} ms/frame, "
        f"{float(result.step_time_s.sum() + result.wait_time_s.sum()):.1f} s in all",
    ]


def handle(args: argparse.Namespace) -> int:
    import cv2

    from visslam.frontend import images
    from visslam.frontend.output import tracked_dataset
    from visslam.frontend.pipeline import track_sequence
    from visslam.io.npz import load_dataset, save_dataset
    from visslam.progress import Progress

    if args.out is None and not args.bench:
        raise ConfigError("-o OUT.npz is required (or give --bench to time the front end without writing)")
    if args.out is not None:
        check_output(args.out, Path(args.file))
    dataset = load_dataset(args.file)
    folder = images.open_folder(args.images)
    frames, source = resolve_frames(args.frames, dataset.n_frames, folder.manifest, args.file)
    images.check_files(folder, frames)
    use_depth = folder.depth_dir is not None and dataset.ground_truth is not None
    if use_depth:  # before the work, as the images
        images.check_depth_files(folder, frames)
    first_left, _ = images.read_pair(folder, frames.start)
    shape = first_left.shape
    for line in images.check_camera(folder.left_path(frames.start), shape, dataset.camera.K, folder.manifest):
        print(f"visslam track: warning: {line}", file=sys.stderr)
    params = params_from_args(args)

    read_s: list[float] = []

    def pairs():
        for pair, seconds in images.prefetch(lambda k: images.read_pair(folder, k, shape), frames):
            read_s.append(seconds)
            yield pair

    threads_before = cv2.getNumThreads()
    cv2.setNumThreads(args.threads)  # deliberate: see --threads
    load_before = os.getloadavg()
    cpu0 = time.process_time()
    source_pairs = pairs()
    try:
        with Progress(len(frames), "track", enabled=not args.quiet) as bar:
            result = track_sequence(source_pairs, len(frames), params, progress=bar.update)
    finally:
        source_pairs.close()  # stops the reading ahead at once on an error or Ctrl-C
        cv2.setNumThreads(threads_before)
    cpu_s = time.process_time() - cpu0
    lines = summary_lines(result, len(frames))
    if source != "all":
        lines.insert(0, f"frames {frames.start}..{frames.stop - 1} (from {source})")
    if args.bench:
        lines += bench_lines(result, np.asarray(read_s), cpu_s, args.threads, load_before, shape)
    if args.out is not None:
        truth = None
        if use_depth:
            from visslam.frontend.truth import depth_at_first, tracked_truth

            depth = depth_at_first(result.observations,
                                   lambda i: images.read_depth(folder.depth_path(frames[i]), shape))
            truth = tracked_truth(result.observations, depth,
                                  dataset.ground_truth.world_T_imu[frames.start:frames.stop], dataset.camera)
        out_ds, notes = tracked_dataset(dataset, frames, result.observations, truth)
        if folder.depth_dir is not None and dataset.ground_truth is None:
            notes.append("depth maps not used: the dataset has no ground-truth poses to place them in the world")
        path = save_dataset(out_ds, args.out, format=dataset.format)
        lines += notes
        lines.append(f"wrote {path} (format {dataset.format}, {out_ds.n_frames} frames, {out_ds.n_landmarks} "
                     "feature columns)")
    print("\n".join(lines))
    return 0
