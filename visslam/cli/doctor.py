"""``visslam doctor DATA.npz``: check from the data alone whether the extrinsic is mirrored."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="check a dataset for a mirrored extrinsic (camera rotation vs gyro)")
    p.add_argument("file", help="course npz file (format A or B)")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from visslam.diagnostics.extrinsic import diagnose
    from visslam.io.npz import load_dataset

    report = diagnose(load_dataset(args.file))
    print(f"{args.file}")
    print(report.describe())
    return 0
