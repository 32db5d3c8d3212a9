"""``visslam doctor DATA.npz``: check the calibration and noise of a dataset from the data alone."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="check a dataset's extrinsic rotation and translation, velocity scale, "
                                      "noise levels and repeated frames from the data alone")
    p.add_argument("file", help="course npz file (format A or B)")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from visslam.diagnostics.doctor import examine
    from visslam.io.npz import load_dataset

    report = examine(load_dataset(args.file))
    print(f"{args.file}")
    print("\n".join(report.lines()))
    return 0
