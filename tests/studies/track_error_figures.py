"""``python -m tests.studies.track_error_figures OUTDIR [--work DIR] [--real DATA.npz TRUTH.tum]``

The figures of docs/track-errors.md: how the pixel error of a track behaves with its age for
the front end (``visslam track`` on the rendered canyon_kitti, 120 frames), the
``tracker_like`` preset and the i.i.d. ``canyon_kitti``, and, for (b) and (c), the real 0027.

- ``track_errors_by_age.png``: median and 90th percentile of ``|uL error|`` and the mismatch
  rate (any channel > 3 px, ``visslam.eval.pixel_errors.MISMATCH_PX``) by track age;
- ``track_errors_autocorrelation.png``: Spearman (rank) correlation of the uL error at ages
  ``a`` and ``a + L`` of the same track, pooled over ``a >= 1`` (the front end's left error is 0
  at age 0 by construction), against the lag ``L``;
- ``track_errors_qq.png``: the uL errors (ages >= 1) and their frame-to-frame steps, each
  divided by its robust (MAD) sigma, against normal quantiles.

Errors: generated files ``z - z_true`` (the stored ``gt_features`` or the true landmarks'
projections, :func:`visslam.eval.pixel_errors.pixel_errors`); the front end against its
depth-map truth (the same function); 0027 against one world point per column fitted with the
truth poses (:func:`simgen.fit_tracks.fit_points`: the point absorbs an offset, so its levels
are relative, its steps are not).

The generated and tracked files are made in ``--work`` (default ``OUTDIR/work``) with the
commands of docs/track-errors.md and reused when present (rendering takes 30-100 s). The real
file is left out when it is absent. Uses the truth by design (a study, not a default).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from scipy import stats

from simgen.fit_tracks import fit_points
from simgen.track_errors import track_order
from visslam.eval.pixel_errors import MISMATCH_PX, pixel_errors
from visslam.filter.run import resolve_extrinsic
from visslam.io.npz import load_dataset

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT.parent / "shared" / "data" / "real"
FRAMES = "0:120"
MAX_AGE = 30
MAX_LAG = 20
COLORS = {"front end": "C0", "tracker_like": "C1", "canyon_kitti (i.i.d.)": "C2", "0027 (KITTI 07)": "C3"}


def run(*args: str) -> None:
    """One CLI command of the docs (the same interpreter), printed, failing loudly."""
    print("$", " ".join(args), flush=True)
    subprocess.run([sys.executable, "-m", *args], check=True, stdout=subprocess.DEVNULL)


def make_files(work: Path) -> dict[str, Path]:
    """The three files of the docs' comparison, made once in ``work``."""
    work.mkdir(parents=True, exist_ok=True)
    canyon, images, tracks = work / "canyon.npz", work / "canyon_img", work / "canyon_tracks.npz"
    tracker = work / "tracker_like.npz"
    if not canyon.exists():
        run("simgen", "generate", str(ROOT / "scenarios/canyon_kitti.toml"), "-o", str(canyon))
    if not (images / "render.json").exists():
        run("simgen", "render", str(ROOT / "scenarios/canyon_kitti.toml"), "-o", str(images), "--frames", FRAMES)
    if not tracks.exists():
        run("visslam.cli.main", "track", str(canyon), str(images), "--frames", FRAMES, "-o", str(tracks))
    if not tracker.exists():
        run("simgen", "generate", str(ROOT / "scenarios/tracker_like.toml"), "-o", str(tracker))
    return {"front end": tracks, "tracker_like": tracker, "canyon_kitti (i.i.d.)": canyon}


def errors_against_truth(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(P, 4) errors sorted by column then frame, their ages (P,) and mismatch flags (P,)."""
    d = load_dataset(path)
    pe = pixel_errors(d)
    o = d.observations
    order, age = track_order(o.frame, o.landmark)
    return pe.error_px[order], age, pe.mismatch()[order]


def errors_against_points(data: Path, truth: Path) -> tuple[np.ndarray, np.ndarray]:
    """0027: errors ``z - projection`` of one fitted point per column (sorted), and their ages."""
    sys.path.insert(0, str(ROOT))
    from tests.studies.real_tracks import truncate, truth_imu_poses

    fixed, how = resolve_extrinsic(load_dataset(data), "auto")
    print(f"0027 extrinsic: {how}")
    n, world_T_imu = truth_imu_poses(fixed, str(truth), "cam")
    ds = truncate(fixed, n)
    e = -fit_points(ds, world_T_imu)[1]
    o = ds.observations
    keep = np.flatnonzero(np.isfinite(e[:, 0]))
    order, age = track_order(o.frame[keep], o.landmark[keep])
    return e[keep][order], age


def rank_autocorrelation(x: np.ndarray, age: np.ndarray, lag: int) -> float:
    """Spearman correlation of ``x`` at ages a and a + lag of the same track (a >= 1)."""
    i = np.arange(age.size - lag)
    i = i[(age[i + lag] == age[i] + lag) & (age[i] >= 1)]
    ok = np.isfinite(x[i]) & np.isfinite(x[i + lag])
    if ok.sum() < 30:
        return float("nan")
    return float(stats.spearmanr(x[i][ok], x[i + lag][ok])[0])


def standardised(x: np.ndarray) -> np.ndarray:
    x = x[np.isfinite(x)]
    return (x - np.median(x)) / (1.4826 * np.median(np.abs(x - np.median(x))))


def save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=90)
    print(f"wrote {path} ({path.stat().st_size / 1000:.0f} kB)")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m tests.studies.track_error_figures",
                                 description=__doc__.split("\n\n")[1].split(":")[0])
    ap.add_argument("outdir", type=Path)
    ap.add_argument("--work", type=Path, help="where the generated and tracked files are made (default OUTDIR/work)")
    ap.add_argument("--real", nargs=2, metavar=("DATA", "TRUTH"), type=Path,
                    default=(REAL / "0027.npz", REAL / "0027_gt_cam0.tum"))
    args = ap.parse_args(argv)
    args.outdir.mkdir(parents=True, exist_ok=True)
    files = make_files(args.work or args.outdir / "work")
    series = {name: errors_against_truth(p) for name, p in files.items()}
    real = None
    if args.real[0].exists() and args.real[1].exists():
        real = errors_against_points(*args.real)
    else:
        print(f"{args.real[0]} absent: 0027 left out")

    # (a) by age
    fig = Figure(figsize=(10, 3.6))
    ax_med, ax_mis = fig.subplots(1, 2)
    ages = np.arange(MAX_AGE + 1)
    print("mismatch rate (> 3 px) by age 1 / 5 / 10:")
    for name, (e, age, bad) in series.items():
        med = [np.nanmedian(np.abs(e[age == a, 0])) for a in ages]
        p90 = [np.nanpercentile(np.abs(e[age == a, 0]), 90) for a in ages]
        mis = np.array([np.mean(bad[age == a]) for a in ages])
        ax_med.plot(ages, med, "-", color=COLORS[name], label=f"{name} median")
        ax_med.plot(ages, p90, "--", color=COLORS[name], label=f"{name} 90 %")
        ax_mis.plot(ages, 100 * mis, "-o", ms=2.5, color=COLORS[name], label=name)
        print(f"  {name:24s} " + " / ".join(f"{100 * mis[a]:.2f} %" for a in (1, 5, 10)))
    ax_med.set(xlabel="track age (frames)", ylabel="|uL error| (px)", title="|uL error| by track age")
    ax_mis.set(xlabel="track age (frames)", ylabel=f"mismatch rate (> {MISMATCH_PX:g} px, any channel) (%)",
               title="mismatches by track age")
    ax_med.legend(fontsize=7)
    ax_mis.legend(fontsize=7)
    fig.tight_layout()
    save(fig, args.outdir / "track_errors_by_age.png")

    # (b) autocorrelation along tracks
    uL = {name: (e[:, 0], age) for name, (e, age, _) in series.items()}
    if real is not None:
        uL["0027 (KITTI 07)"] = (real[0][:, 0], real[1])
    fig = Figure(figsize=(6, 3.6))
    ax = fig.subplots()
    lags = np.arange(1, MAX_LAG + 1)
    for name, (x, age) in uL.items():
        r = [rank_autocorrelation(x, age, L) for L in lags]
        ax.plot(lags, r, "-o", ms=2.5, color=COLORS[name], label=name)
        print(f"rank autocorrelation of uL, {name}: lag 1 {r[0]:.3f}, lag 5 {r[4]:.3f}, lag 10 {r[9]:.3f}")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set(xlabel="lag L (frames)", ylabel="Spearman corr(e(a), e(a+L))", title="uL error along tracks",
           ylim=(-0.2, 1.0))
    ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, args.outdir / "track_errors_autocorrelation.png")

    # (c) QQ plots: the errors, and their steps
    fig = Figure(figsize=(10, 3.8))
    ax_e, ax_s = fig.subplots(1, 2)
    p = np.linspace(0.0005, 0.9995, 400)
    q = stats.norm.ppf(p)
    for name, (x, age) in uL.items():
        lag1 = np.flatnonzero(age[1:] == age[:-1] + 1) + 1
        for ax, v in ((ax_e, x[age >= 1]), (ax_s, x[lag1] - x[lag1 - 1])):
            ax.plot(q, np.quantile(standardised(v), p), "-", color=COLORS[name], label=name)
    for ax, what in ((ax_e, "uL error (ages >= 1)"), (ax_s, "uL step e(a) - e(a-1)")):
        ax.plot(q, q, "k:", lw=0.8, label="normal")
        ax.set(xlabel="normal quantile", ylabel="standardised (/ MAD sigma)", title=what, ylim=(-15, 15))
        ax.legend(fontsize=7)
    fig.tight_layout()
    save(fig, args.outdir / "track_errors_qq.png")


if __name__ == "__main__":
    main()
