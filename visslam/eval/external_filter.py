"""Run a user's filter on one dataset: a program in any language (``--command``) or a Python
function in this process (a plugin), returning its estimate or one line saying why not.

A command is a template split like a shell line (:func:`shlex.split`) in which ``{input}`` is
replaced by the course-format npz of the run (without ground truth) and ``{output}`` by the
estimate file the program must write (:mod:`visslam.io.estimate`), both in a fresh temporary
folder per run; nothing else is substituted, so other braces reach the program as typed. The
program runs in the directory the command was given in (relative paths in it work), with stdin
closed and the environment of this process plus ``VISSLAM_RUN`` (the run index) and
``VISSLAM_SEED`` (the run's seed); on timeout its whole process group is killed.

With ``serve`` the program is started once per worker and kept: for each run it reads one line
``INPUT<TAB>OUTPUT<TAB>RUN<TAB>SEED`` on its stdin, writes the estimate to OUTPUT and answers
with one line on its stdout starting ``ok`` (or ``error: WHY`` for a run it gives up on; other
lines are skipped); end of stdin means stop. This spares an interpreted program its start-up (Python's numpy import, Julia's
compilation) on every run. A server that dies or overruns the timeout is a failed run and is
started afresh for the next one.
"""

from __future__ import annotations

import importlib
import os
import select
import shlex
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from visslam.errors import ConfigError, DatasetError, VisslamError, one_line
from visslam.io.dataset import Dataset
from visslam.io.estimate import Estimate, read_estimate, validate
from visslam.io.npz import LAYOUTS

INPUT, OUTPUT = "{input}", "{output}"
INPUT_NAME = "input.npz"
DEFAULT_OUTPUT_NAME = "estimate.npz"
STDERR_LINE_CHARS = 200  # the last stderr line is cut to this in the summary


@dataclass(frozen=True)
class CommandFilter:
    """A user's program (picklable: sent to worker processes).

    Attributes
    ----------
    argv : the template's words, with ``{input}`` / ``{output}`` still in them
    timeout_s : wall-time limit of one run (None: none)
    output_name : the file name ``{output}`` stands for (its content tells npz from text)
    text : the template as the user wrote it, for reports
    cwd : the program's working directory (where the command was given)
    registry : a folder where each running program leaves its process group id, so that an
        interrupted study can stop them (:func:`stop_programs`); None: not recorded
    input_layout : "dense" (the course's ``features`` (4, M, N), default) or "sparse" (the
        ``obs_*`` keys, linear in the observations: for long sequences), see :mod:`visslam.io.npz`
    serve : the program is a server kept per worker (see the module docstring), its argv
        without ``{input}`` / ``{output}``
    """

    argv: tuple[str, ...]
    timeout_s: float | None = None
    output_name: str = DEFAULT_OUTPUT_NAME
    text: str = ""
    cwd: str | None = None
    registry: str | None = None
    input_layout: str = "dense"
    serve: bool = False

    @property
    def label(self) -> str:
        """A short name for tables: the program's file name (or the script's, for interpreters)."""
        words = [w for w in self.argv if INPUT not in w and OUTPUT not in w and not w.startswith("-")]
        interpreters = {"python", "python3", "bash", "sh", "julia", "Rscript", "node", "octave", "matlab"}
        name = Path(words[0]).name if words else "command"
        if Path(name).name.rstrip("0123456789.") in interpreters and len(words) > 1:
            name = Path(words[1]).name
        return name


@dataclass(frozen=True)
class PluginFilter:
    """A Python function ``f(dataset) -> Estimate`` named ``"module:function"`` (imported in
    the worker, so it is picklable by name)."""

    spec: str

    @property
    def label(self) -> str:
        return self.spec.rpartition(":")[2] or self.spec


def parse_command(template: str, timeout_s: float | None = None,
                  output_name: str = DEFAULT_OUTPUT_NAME, input_layout: str = "dense",
                  serve: bool = False) -> CommandFilter:
    """The :class:`CommandFilter` of a template such as ``"./myekf {input} {output}"``.

    Raises
    ------
    ConfigError
        when the template does not split, lacks ``{input}`` or ``{output}``, or its program is
        not found (before any run starts, rather than once per run).
    """
    try:
        argv = tuple(shlex.split(template))
    except ValueError as exc:
        raise ConfigError(f"--command {template!r}: {exc}") from None
    if not argv:
        raise ConfigError("--command: empty")
    for key, what in ((INPUT, "the dataset npz the program reads"), (OUTPUT, "the estimate file it writes")):
        if serve and any(key in w for w in argv):
            raise ConfigError(f"--command {template!r}: a --serve program reads {key} from its stdin, one "
                              "line per run; leave it out of the command")
        if not serve and not any(key in w for w in argv):
            raise ConfigError(f"--command {template!r}: has no {key} ({what})")
    if INPUT in argv[0] or OUTPUT in argv[0]:
        raise ConfigError(f"--command {template!r}: the first word must be the program")
    if shutil.which(argv[0]) is None:
        raise ConfigError(f"--command: program {argv[0]!r} not found (not on PATH, or not executable)")
    cwd = os.getcwd()
    if timeout_s is not None and not timeout_s > 0:
        raise ConfigError(f"--timeout must be > 0 s, got {timeout_s:g}")
    if not output_name or "/" in output_name or output_name in (".", "..", INPUT_NAME):
        raise ConfigError(f"--output-name {output_name!r}: a plain file name other than {INPUT_NAME}")
    if input_layout not in LAYOUTS:
        raise ConfigError(f"--input-layout {input_layout!r}: one of {', '.join(LAYOUTS)}")
    return CommandFilter(argv, timeout_s, output_name, template, cwd, input_layout=input_layout, serve=serve)


def parse_plugin(spec: str) -> PluginFilter:
    """A :class:`PluginFilter`, checked to import (ConfigError naming the spec otherwise)."""
    load_plugin(spec)
    return PluginFilter(spec)


def load_plugin(spec: str) -> Callable[[Dataset], Estimate]:
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ConfigError(f"plugin {spec!r}: expected MODULE:FUNCTION")
    try:
        fn = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"plugin {spec!r}: cannot be loaded ({one_line(exc)})") from None
    if not callable(fn):
        raise ConfigError(f"plugin {spec!r}: not callable")
    return fn


class RunFailed(VisslamError):
    """The user's filter failed on one run; the message is the summary's line for it (its exit
    status, or timeout, and the last line of its stderr; or what is wrong with its estimate)."""


def _last_line(data: bytes) -> str:
    lines = [s.strip() for s in data.decode("utf-8", errors="replace").splitlines() if s.strip()]
    if not lines:
        return "(no stderr)"
    s = one_line(lines[-1])
    return s if len(s) <= STDERR_LINE_CHARS else s[:STDERR_LINE_CHARS - 3] + "..."


def _status(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by signal {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit status {returncode}"


def run_command(cmd: CommandFilter, dataset: Dataset, env: dict[str, str] | None = None) -> tuple[Estimate, float]:
    """Write ``dataset`` (course npz, without its ground truth) to a temporary folder, run the
    program on it and read its estimate.

    Returns
    -------
    the validated estimate, and the program's wall time (s, from start to exit)

    Raises
    ------
    RunFailed
        one line: the exit status (or signal, or timeout) with the last stderr line, or the
        estimate file's first problem.
    """
    from visslam.io.npz import save_dataset

    work = Path(tempfile.mkdtemp(prefix="visslam-run-"))
    try:
        inp, out = work / INPUT_NAME, work / cmd.output_name
        # stored, not deflated: faster both ways, and readable by npz readers without zlib (cnpy)
        save_dataset(replace(dataset, ground_truth=None), inp, dataset.format or "B", compresslevel=None,
                     layout=cmd.input_layout)
        if cmd.serve:
            elapsed = _server(cmd).request(inp, out, env or {})
            return _estimate(cmd, out, "(a --serve program)"), elapsed
        argv = [w.replace(INPUT, str(inp)).replace(OUTPUT, str(out)) for w in cmd.argv]
        t0 = time.perf_counter()
        try:
            proc = subprocess.Popen(argv, cwd=cmd.cwd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.PIPE, env={**os.environ, **(env or {})},
                                    start_new_session=True)  # its own group: a timeout kills its children too
        except OSError as exc:  # e.g. a Dask worker on a machine without the program or the folder
            raise RunFailed(f"cannot start {argv[0]!r} in {cmd.cwd}: {exc.strerror or exc}") from None
        entry = _register(cmd.registry, proc)
        try:
            if entry is not None and (Path(cmd.registry) / STOP).exists():  # the study was interrupted
                _kill_group(proc)
            _, err = proc.communicate(timeout=cmd.timeout_s)
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            _, err = proc.communicate()
            raise RunFailed(f"timed out after {cmd.timeout_s:g} s (killed): {_last_line(err)}") from None
        except BaseException:  # Ctrl-C: leave no program running
            _kill_group(proc)
            proc.wait()
            raise
        finally:
            if entry is not None:
                entry.unlink(missing_ok=True)
        elapsed = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RunFailed(f"{_status(proc.returncode)}: {_last_line(err)}")
        return _estimate(cmd, out, _last_line(err)), elapsed
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _estimate(cmd: CommandFilter, out: Path, stderr_line: str) -> Estimate:
    """The estimate a program reported done, read and checked (RunFailed otherwise)."""
    if not out.is_file():
        raise RunFailed(f"exit status 0 but no estimate written to {{output}} ({cmd.output_name}): {stderr_line}")
    try:
        return read_estimate(out)
    except DatasetError as exc:
        raise RunFailed(f"bad estimate: {exc}") from None


class _Server:
    """A ``serve`` program kept running in this worker (one line per run on stdin / stdout)."""

    def __init__(self, cmd: CommandFilter) -> None:
        self.cmd = cmd
        self.log = tempfile.TemporaryFile()  # its stderr, for the last line of a failure
        try:
            self.proc = subprocess.Popen(list(cmd.argv), cwd=cmd.cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                         stderr=self.log, bufsize=0, start_new_session=True)
        except OSError as exc:
            self.log.close()
            raise RunFailed(f"cannot start {cmd.argv[0]!r} in {cmd.cwd}: {exc.strerror or exc}") from None
        self.buf = b""  # what it printed past the last line read
        self.entry = _register(cmd.registry, self.proc)  # stays while it runs: the study's end stops it
        if self.entry is not None and (Path(cmd.registry) / STOP).exists():
            _kill_group(self.proc)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def last_stderr(self) -> str:
        self.log.seek(0)
        return _last_line(self.log.read()[-4096:])

    def request(self, inp: Path, out: Path, env: dict[str, str]) -> float:
        """Ask for one run's estimate; the wall time to the answer (RunFailed: one line)."""
        line = f"{inp}\t{out}\t{env.get('VISSLAM_RUN', '')}\t{env.get('VISSLAM_SEED', '')}\n".encode()
        t0 = time.perf_counter()
        try:
            self.proc.stdin.write(line)
        except (BrokenPipeError, OSError):
            pass  # it is gone: reading says how
        deadline = None if self.cmd.timeout_s is None else time.monotonic() + self.cmd.timeout_s
        try:
            while True:  # other lines it prints on stdout are not answers: skip them
                answer = self._readline(deadline)
                if answer is None or answer == b"" or answer.strip().lower().startswith((b"ok", b"error")):
                    break
        except BaseException:
            self.stop(kill=True)
            raise
        if answer is None:
            last = self.last_stderr()
            self.stop(kill=True)
            raise RunFailed(f"timed out after {self.cmd.timeout_s:g} s (killed): {last}")
        if answer == b"":
            self.proc.wait()
            status, last = _status(self.proc.returncode), self.last_stderr()
            self.stop()
            raise RunFailed(f"{status} before answering: {last}")
        text = one_line(answer.decode("utf-8", errors="replace").strip())
        if text.lower().startswith("error"):
            raise RunFailed(f"the program answered {text[:STDERR_LINE_CHARS]!r}")
        return time.perf_counter() - t0

    def _readline(self, deadline: float | None) -> bytes | None:
        """One line of its stdout (without the newline); b"" at its end, None at ``deadline``
        (``time.monotonic``)."""
        fd = self.proc.stdout.fileno()
        buf = self.buf
        while b"\n" not in buf:
            wait = None if deadline is None else deadline - time.monotonic()
            if wait is not None and wait <= 0:
                return None
            ready, _, _ = select.select([fd], [], [], wait)
            if not ready:
                return None
            chunk = os.read(fd, 65536)
            if not chunk:
                return b""
            buf += chunk
        line, self.buf = buf.split(b"\n", 1)
        return line

    def stop(self, kill: bool = False, grace_s: float = 2.0) -> None:
        """End it: close its stdin (its signal to stop) and wait ``grace_s``, else kill its group."""
        if not kill and self.alive():
            try:
                self.proc.stdin.close()
                self.proc.wait(grace_s)
            except (OSError, subprocess.TimeoutExpired):
                kill = True
        if self.alive() or kill:
            _kill_group(self.proc)
            self.proc.wait()
        for f in (self.proc.stdin, self.proc.stdout):
            try:
                f.close()
            except OSError:
                pass
        self.log.close()
        if self.entry is not None:
            self.entry.unlink(missing_ok=True)
        _SERVERS.pop(self.cmd, None)


_SERVERS: dict[CommandFilter, _Server] = {}  # this worker's running servers


def _server(cmd: CommandFilter) -> _Server:
    """This worker's server for ``cmd``, started on first use (and after it died)."""
    s = _SERVERS.get(cmd)
    if s is not None and not s.alive():
        s.stop()
        s = None
    if s is None:
        if not _SERVERS:  # a pool worker ends through multiprocessing, which skips atexit
            import atexit
            from multiprocessing import util

            util.Finalize(None, stop_servers, exitpriority=10)
            atexit.register(stop_servers)
        s = _SERVERS[cmd] = _Server(cmd)
    return s


def stop_servers() -> None:
    """Stop every server of this process (end of a study, or of a worker)."""
    for s in list(_SERVERS.values()):
        s.stop()


STOP = "stop"  # the marker an interrupted study leaves in the registry


def _register(registry: str | None, proc: subprocess.Popen) -> Path | None:
    """Record the program's process group (= its pid: a new session) in ``registry``; None when
    there is none or it is not reachable (a Dask worker on another machine)."""
    if registry is None:
        return None
    entry = Path(registry) / str(proc.pid)
    try:
        entry.touch()
    except OSError:
        return None
    return entry


def stop_programs(registry: str | os.PathLike[str]) -> int:
    """Kill the process groups of the programs recorded in ``registry`` (an interrupted study;
    the workers' own interrupts are ignored, so they would wait for them), and mark it so that a
    program started after this scan is killed by its worker. Returns how many were signalled."""
    reg = Path(registry)
    (reg / STOP).touch()
    n = 0
    for entry in reg.iterdir():
        if entry.name.isdigit():
            try:
                os.killpg(int(entry.name), signal.SIGKILL)
                n += 1
            except (ProcessLookupError, PermissionError):
                pass
    return n


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def run_plugin(plugin: PluginFilter, dataset: Dataset) -> tuple[Estimate, float]:
    """Call the plugin on ``dataset`` without its ground truth; its estimate (validated) and
    wall time. An exception of the plugin is a RunFailed line (its type and message)."""
    fn = load_plugin(plugin.spec)
    t0 = time.perf_counter()
    try:
        est = fn(replace(dataset, ground_truth=None))
    except Exception as exc:  # noqa: BLE001 -- the user's code: one line per run, never a traceback
        raise RunFailed(f"{type(exc).__name__}: {one_line(exc)}") from None
    elapsed = time.perf_counter() - t0
    if not isinstance(est, Estimate):
        raise RunFailed(f"returned {type(est).__name__}, expected visslam.io.estimate.Estimate")
    try:
        return validate(est, f"plugin {plugin.spec}"), elapsed
    except DatasetError as exc:
        raise RunFailed(f"bad estimate: {exc}") from None


def run_external(flt: CommandFilter | PluginFilter, dataset: Dataset, env: dict[str, str] | None = None
                 ) -> tuple[Estimate, float]:
    """The estimate of ``flt`` on ``dataset`` and the filter's wall time (see :func:`run_command`,
    :func:`run_plugin`)."""
    if isinstance(flt, CommandFilter):
        return run_command(flt, dataset, env)
    return run_plugin(flt, dataset)
