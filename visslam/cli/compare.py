"""``visslam compare MC.npz MC.npz ...``: Monte Carlo studies side by side, estimators x scenarios.

Any study file works: ``visslam montecarlo --out`` of a built-in filter or of an external one
(``--command``), or ``ConsistencyResult.save`` of ``visslam.testing``. Studies are grouped by
scenario; each group prints one column per estimator. ``--format csv|md|tex`` prints the table
of every (scenario, estimator) instead, ``--table FILE`` writes it (format by suffix), ``--box``
/ ``--violin`` draw per-run ATE and ANEES across estimators x scenarios.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from visslam.cli import argtypes
from visslam.errors import ConfigError
from visslam.eval.comparison import study_label  # noqa: F401 -- re-exported (older callers)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="Monte Carlo studies side by side (estimators x scenarios): ANEES and "
                                       "verdicts, ATE, tables as CSV/Markdown/LaTeX, box/violin plots",
                       description=__doc__.replace("``", ""))
    p.add_argument("studies", nargs="+", type=argtypes.path, metavar="MC.npz",
                   help="files written by visslam montecarlo --out (built-in or --command) or visslam.testing")
    p.add_argument("--label", action="append", default=None, metavar="NAME",
                   help="estimator name of each study, in order (repeat; default: the study's own label)")
    p.add_argument("--plot", type=argtypes.path, default=None, metavar="FILE.png",
                   help="write ANEES over time, one line per study, with the chi-square band (one scenario)")
    p.add_argument("--box", type=argtypes.path, default=None, metavar="FILE.png",
                   help="box plots of per-run ATE and ANEES, estimators x scenarios")
    p.add_argument("--violin", type=argtypes.path, default=None, metavar="FILE.png",
                   help="the same as violin plots")
    p.add_argument("--format", choices=("text", "csv", "md", "tex"), default="text",
                   help="stdout: the side-by-side text (default) or the estimators x scenarios table")
    p.add_argument("--table", type=argtypes.path, action="append", default=None, metavar="FILE",
                   help="write the estimators x scenarios table; .csv, .md or .tex by suffix (repeat)")
    p.add_argument("--alpha", type=argtypes.significance, default=0.01, help="family-wise significance (default 0.01)")
    p.add_argument("--checkpoints", type=argtypes.positive_int, default=10, metavar="K",
                   help="evenly spaced frames where pose NEES is tested (default 10, Bonferroni)")
    p.set_defaults(handler=run)


def format_comparison(labels: list[str], checks_by_study: list[dict], mcs: list) -> str:
    """The side-by-side table: one row per quantity, one ``ANEES verdict`` column per study."""
    import numpy as np

    width = max(26, *(len(lab) + 2 for lab in labels))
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


def _check_output(path: Path | None, flag: str) -> None:
    if path is None:
        return
    if path.is_dir():
        raise ConfigError(f"{flag} {path}: is a directory (expected a file name)")
    argtypes.check_can_create(path.resolve().parent, flag)


def _save(fig, path: Path, flag: str) -> None:
    from visslam.plot.save import save_png

    try:
        save_png(fig, path)
    except OSError as exc:
        raise ConfigError(f"{flag} {path}: cannot write ({exc.strerror or exc})") from None
    print(f"wrote {path}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from visslam.eval import comparison
    from visslam.eval.montecarlo import POSE_BLOCKS, load_montecarlo
    from visslam.eval.run_eval import POSE_DOF
    from visslam.io.tables import format_of, render, write_table

    for flag, values in (("--table", args.table), ("--label", args.label)):
        if values is not None and not all(isinstance(v, (str, Path)) and str(v) for v in values):
            raise ConfigError(f"{flag}: expected a {'file name' if flag == '--table' else 'name'} after it")
    for flag, path in (("--plot", args.plot), ("--box", args.box), ("--violin", args.violin),
                       *(("--table", t) for t in args.table or ())):  # before the work, not after the table
        _check_output(path, flag)
        if flag == "--table":
            format_of(path)
    if args.label is not None and len(args.label) != len(args.studies):
        raise ConfigError(f"--label given {len(args.label)} times for {len(args.studies)} studies (one per study, in order)")
    mcs = [load_montecarlo(p) for p in args.studies]
    labels = args.label or [comparison.study_label(m) for m in mcs]
    summaries = [comparison.summarize(m, lab, args.alpha, args.checkpoints) for m, lab in zip(mcs, labels)]
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(summaries):
        groups.setdefault(s.scenario, []).append(i)
    for scen, idx in groups.items():
        frames = sorted({summaries[i].frames for i in idx})
        if len(frames) != 1:
            raise ConfigError(f"studies of {scen} differ in length (frames {frames}); compare studies of one "
                              "scenario size")
    if args.plot is not None and len(groups) != 1:
        raise ConfigError(f"--plot draws one scenario, got {len(groups)} ({', '.join(groups)}); use --box or --violin")

    if args.format == "text":
        for n, (scen, idx) in enumerate(groups.items()):
            cols = [f"{labels[i]} ({mcs[i].n_runs} runs)" for i in idx]
            if n:
                print()
            print(f"{scen}: {len(idx)} studies; pose rows at the worst of {args.checkpoints} checkpoints "
                  f"(Bonferroni), landmark/nis pooled; alpha {args.alpha:g}")
            print(format_comparison(cols, [summaries[i].checks for i in idx], [mcs[i] for i in idx]))
    else:
        headers, rows = (comparison.tidy_table if args.format == "csv" else comparison.compact_table)(summaries)
        print(render(args.format, headers, rows), end="")
    for path in args.table or ():
        fmt = format_of(path)
        headers, rows = (comparison.tidy_table if fmt == "csv" else comparison.compact_table)(summaries)
        try:
            write_table(path, headers, rows)
        except OSError as exc:
            raise ConfigError(f"--table {path}: cannot write ({exc.strerror or exc})") from None
        print(f"wrote {path}", file=sys.stderr)

    if args.plot is not None:
        from visslam.plot.compare import anees_comparison_figure

        poses = {lab: m.pose_nees for lab, m in zip(labels, mcs) if np.isfinite(m.pose_nees).any()}
        if not poses:
            raise ConfigError("no study estimates poses (mapping mode): nothing to plot")
        fig = anees_comparison_figure(mcs[0].timestamps_s, poses, {b: POSE_DOF[b] for b in POSE_BLOCKS}, args.alpha,
                                      ", ".join(groups))
        _save(fig, args.plot, "--plot")
    for flag, path, kind in (("--box", args.box, "box"), ("--violin", args.violin, "violin")):
        if path is None:
            continue
        from visslam.plot.distributions import distributions_figure

        panels = [("ATE position per run [m]", comparison.distributions(summaries, "ate"), None, False)]
        for what, name in (("pose_anees", "pose"), ("landmark_anees", "landmark")):
            data = comparison.distributions(summaries, what)
            if any(x.size for d in data.values() for x in d.values()):
                panels.append((f"{name} ANEES per run (dof {comparison.DOF[what]})", data, float(comparison.DOF[what]),
                               True))
        _save(distributions_figure(panels, kind, f"{len(set(labels))} estimators x {len(groups)} scenarios"),
              path, flag)
    return 0
