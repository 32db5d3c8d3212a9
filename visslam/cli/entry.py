"""What both command lines (``visslam``, ``simgen``) do around a command: termination signals
unwind like Ctrl-C (so ``finally`` blocks remove temporaries), and the toolkit's errors become
one line on stderr with exit status 2, never a traceback."""

from __future__ import annotations

import argparse
import os
import sys

from visslam.errors import VisslamError, describe_os_error, one_line

EXIT_USAGE = 2  # bad input: a file, key, field or option
EXIT_INTERRUPTED = 130


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def unwind_on_termination() -> None:
    """Make SIGTERM and SIGHUP raise KeyboardInterrupt in the main thread (a no-op elsewhere)."""
    import signal

    for sig in (signal.SIGTERM, signal.SIGHUP):
        try:
            signal.signal(sig, _terminate)
        except (ValueError, OSError, AttributeError):  # not the main thread, or no such signal here
            pass


def run_command(prog: str, args: argparse.Namespace) -> int:
    """Call ``args.handler(args)`` and turn what it raises into an exit status and one line
    prefixed ``"{prog} {command}: "``."""
    where = f"{prog} {args.command}"
    try:
        return int(args.handler(args) or 0)
    except VisslamError as exc:
        print(f"{where}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # the reader went away (``| head``): stop quietly, as other tools do
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # an output path the user named cannot be created or written
        print(f"{where}: error: {one_line(describe_os_error(exc))}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{where}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
