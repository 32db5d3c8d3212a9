"""``visslam info FILE``: print a dataset summary."""

from __future__ import annotations

import argparse

from visslam.io.npz import load_dataset
from visslam.io.summary import format_summary, summarize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="summarize a dataset file (format, sizes, tracks, disparity)")
    p.add_argument("file", help="course npz file (format A or B, real or generated)")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    print(format_summary(summarize(load_dataset(args.file))))
    return 0
