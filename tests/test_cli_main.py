"""The CLI's last line of defence: expected errors become one line and exit status 2."""

from __future__ import annotations

import pytest

from visslam.cli import main as cli
from visslam.errors import DatasetError


@pytest.mark.parametrize("exc", [OSError(28, "No space left on device", "out/results.npz"),
                                 DatasetError("x.npz", "K", "missing")])
def test_errors_become_one_line_exit_2(monkeypatch, capsys, exc):
    def handler(args):
        raise exc

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    parser.set_defaults(handler=handler)
    sub = next(a for a in parser._actions if a.dest == "command")
    sub.choices["info"].set_defaults(handler=handler)
    assert cli.main(["info", "whatever.npz"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("visslam info: error: ") and "Traceback" not in err


def test_other_exceptions_are_not_swallowed(monkeypatch):
    """Bugs must stay loud: only the documented error types are turned into one line."""
    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    sub = next(a for a in parser._actions if a.dest == "command")
    sub.choices["info"].set_defaults(handler=lambda args: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        cli.main(["info", "whatever.npz"])
