"""``visslam compare MC.npz MC.npz ...``: Monte Carlo studies side by side (one column each)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from visslam.cli import argtypes
from visslam.errors import ConfigError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="Monte Carlo studies side by side: ANEES and verdicts per study, ATE, "
                                       "one NEES figure", description=__doc__)
    p.add_argument("studies", nargs="+", type=argtypes.path, metavar="MC.npz", help="files written by visslam montecarlo --out")
    p.add_argument("--plot", type=argtypes.path, default=None, metavar="FILE.png",
                   help="write ANEES over time, one line per study, with the chi-square band")
    p.add_argument("--alpha", type=argtypes.significance, default=0.01, help="family-wise significance (default 0.01)")
    p.add_argument("--checkpoints", type=argtypes.positive_int, default=10, metavar="K",
                   help="evenly spaced frames where pose NEES is tested (default 10, Bonferroni)")
    p.set_defaults(handler=run)


def study_label(mc) -> str:
    """A study's column title: its filter variant (slam), the user's program (external) or mode."""
    if mc.mode == "external":
        return mc.info.get("filter", "external")
    if mc.mode != "slam":
        return mc.mode
    chart = {"cartesian": "xyz", "inverse_depth": "idp"}.get(mc.info.get("landmark_chart", "cartesian"), "?")
    return f"{mc.info.get('filter', 'ekf')}+{chart}"


def format_comparison(labels: list[str], checks_by_study: list[dict], mcs: list) -> str:
    """The side-by-side table: one row per quantity, one ``ANEES verdict`` column per study."""
    import numpy as np

    width = 26
    head = f"{'quantity':<10} {'dof':>3}  " + "".join(f"{lab:>{width}}" for lab in labels)
    lines = [head]
    quantities = []
    for c in checks_by_study:
        quantities += [q for q in c if q not in quantities]
    for q in quantities:
        cells, dof, interval = [], "", ""
        for c in checks_by_study:
            if q in c:
                k = c[q]
                dof = str(k.dof)
                cells.append(f"{k.anees:>9.3f} {k.verdict:<11}")
                interval = f"[{k.lo:.3f}, {k.hi:.3f}]" if len({s[q].n for s in checks_by_study if q in s}) == 1 else "per study"
            else:
                cells.append("-")
        lines.append(f"{q:<10} {dof:>3}  " + "".join(f"{s:>{width}}" for s in cells) + f"   {interval}")
    lines.append(f"{'ATE [m]':<10} {'':>3}  " + "".join(f"{float(np.mean(m.ate_position_m)):>{width}.4f}" for m in mcs))
    lines.append(f"{'ATE [deg]':<10} {'':>3}  " + "".join(f"{float(np.mean(m.ate_rotation_deg)):>{width}.4f}" for m in mcs))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from visslam.eval.consistency import default_checkpoints
    from visslam.eval.montecarlo import POSE_BLOCKS, consistency_checks, load_montecarlo
    from visslam.eval.run_eval import POSE_DOF

    if args.plot is not None:  # before the work, not after the table
        if args.plot.is_dir():
            raise ConfigError(f"--plot {args.plot}: is a directory (expected a file name)")
        argtypes.check_can_create(args.plot.resolve().parent, "--plot")
    mcs = [load_montecarlo(p) for p in args.studies]
    n_frames = {m.timestamps_s.shape[0] for m in mcs}
    if len(n_frames) != 1:
        raise ConfigError(f"studies differ in length (frames {sorted(n_frames)}); compare studies of one scenario")
    labels = [f"{study_label(m)} ({m.n_runs} runs)" for m in mcs]
    cp = default_checkpoints(n_frames.pop(), args.checkpoints)
    checks = [{c.quantity: c for c in consistency_checks(m, args.alpha, cp)} for m in mcs]
    scen = sorted({Path(m.scenario).name for m in mcs})
    print(f"{', '.join(scen)}: {len(mcs)} studies; pose rows at the worst of {args.checkpoints} checkpoints "
          f"(Bonferroni), landmark/nis pooled; alpha {args.alpha:g}")
    print(format_comparison(labels, checks, mcs))
    if args.plot is not None:
        from visslam.plot.compare import anees_comparison_figure
        from visslam.plot.save import save_png

        poses = {lab: m.pose_nees for lab, m in zip(labels, mcs) if np.isfinite(m.pose_nees).any()}
        if not poses:
            raise ConfigError("no study estimates poses (mapping mode): nothing to plot")
        fig = anees_comparison_figure(mcs[0].timestamps_s, {k.rsplit(" (", 1)[0]: v for k, v in poses.items()},
                                      {b: POSE_DOF[b] for b in POSE_BLOCKS}, args.alpha, ", ".join(scen))
        try:
            save_png(fig, args.plot)
        except OSError as exc:
            raise ConfigError(f"--plot {args.plot}: cannot write ({exc.strerror or exc})") from None
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0
