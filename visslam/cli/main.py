"""visslam: EKF stereo visual-inertial SLAM toolkit.

``visslam`` entry point: parses arguments, dispatches, turns errors into one line.

Each command lives in its own module under ``visslam.cli`` exposing
``register(subparsers)``; the module's handler returns an exit status.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from visslam import __version__
from visslam.cli import argtypes


def _commands() -> list[Callable[[argparse._SubParsersAction], None]]:
    from visslam.cli import info

    registrars = [info.register]
    # Optional commands register themselves when their modules exist.
    for name in ("run", "smooth", "doctor", "eval", "montecarlo", "compare", "bench", "benchmark", "track", "features"):
        try:
            module = __import__(f"visslam.cli.{name}", fromlist=["register"])
        except ModuleNotFoundError as exc:
            if exc.name != f"visslam.cli.{name}":
                raise
            continue
        registrars.append(module.register)
    return registrars


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="visslam", description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--version", action="version", version=f"visslam {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in _commands():
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from visslam.cli.entry import run_command, unwind_on_termination

    unwind_on_termination()  # SIGTERM / SIGHUP clean up like Ctrl-C
    parser = build_parser()
    args = parser.parse_args(argv)
    argtypes.check_single_values(parser, args)
    args.command_line = ["visslam", *(sys.argv[1:] if argv is None else argv)]  # for reports
    return run_command("visslam", args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
