"""``visslam doctor DATA.npz``: check from the data alone whether the extrinsic is mirrored, and
which frame the linear velocities are in (the latter with the extrinsic fixed when mirrored)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("doctor", help="check a dataset for a mirrored extrinsic (camera rotation vs gyro)")
    p.add_argument("file", help="course npz file (format A or B)")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    from visslam.diagnostics import velocity_frame
    from visslam.diagnostics.extrinsic import diagnose
    from visslam.filter.run import flip_extrinsic
    from visslam.io.npz import load_dataset

    dataset = load_dataset(args.file)
    report = diagnose(dataset)
    print(f"{args.file}")
    print(report.describe())
    print(velocity_frame.diagnose(flip_extrinsic(dataset) if report.verdict == "mirrored" else dataset).describe())
    return 0
