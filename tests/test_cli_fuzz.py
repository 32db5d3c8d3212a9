"""Fuzz every option of every command: a bad value is one error line naming the flag and exit 2,
nothing is left behind; a value that is accepted gives a successful run whose outputs are finite.

The options are found by walking the parsers, so a new option is fuzzed without editing this
file. Values come from a fixed list of nasty strings and from hypothesis (derandomized by the
project profile). ``--dask`` is left out: any address is accepted and then connected to.
"""

from __future__ import annotations

import argparse
import contextlib
import io
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from frontend_synth import small_dataset, stereo_sequence, write_folder
from simgen.cli import build_parser as simgen_parser
from simgen.cli import main as simgen_main
from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.cli.main import build_parser as visslam_parser
from visslam.cli.main import main as visslam_main
from visslam.errors import one_line
from visslam.io.npz import load_dataset, save_dataset
from visslam.io.results import save_tum

pytestmark = pytest.mark.slow  # the walk of every option: hundreds of command runs, minutes in all

ROOT = Path(__file__).resolve().parents[1]
NASTY = ["", " ", "nan", "inf", "-inf", "-1", "0", "1e400", "1e300", "-1e300", "1e-320", "abc", "1,2",
         "1,2,3,4,5", ",", "1,,2", "0x10", "/dev/null", "/nonexistent/dir/x", "é", "--", "2:1"]
SKIP = {"--dask", "--help", "--version"}
TINY_SCENARIO = """seed = 1
[trajectory]
kind = "loop"
n_frames = 12
[camera]
max_range_m = 30.0
"""
TINY_RENDER = """seed = 1
[trajectory]
kind = "loop"
n_frames = 3
[camera]
width_px = 64
height_px = 48
fx = 40.0
fy = 40.0
cx = 32.0
cy = 24.0
"""


def _options(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    found = []
    for cmd, p in sub.choices.items():
        for a in p._actions:
            if a.option_strings and a.nargs != 0 and not (set(a.option_strings) & SKIP):
                found.append((cmd, a.option_strings[-1]))
    return found


OPTIONS = [("visslam", c, f) for c, f in _options(visslam_parser())] + \
          [("simgen", c, f) for c, f in _options(simgen_parser())]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("inputs")
    scenario = d / "tiny.toml"
    scenario.write_text(TINY_SCENARIO)
    (d / "render.toml").write_text(TINY_RENDER)
    data = save_dataset(generate(override(load_scenario(ROOT / "scenarios" / "kitti03_like.toml"),
                                          trajectory__n_frames=20), seed=1), d / "data.npz")
    assert load_dataset(data).n_landmarks > 20  # so the commands' work is exercised
    truth = save_tum(d / "truth.tum", load_dataset(data).timestamps_s, load_dataset(data).ground_truth.world_T_imu)
    assert visslam_main(["run", str(data), "-q", "-o", str(d / "run"), "--fix-extrinsic", "none"]) == 0
    assert visslam_main(["montecarlo", str(scenario), "--runs", "2", "--mode", "predict", "--workers", "1", "-q",
                         "-o", str(d / "mc.npz")]) == 0
    bare = save_dataset(small_dataset(6, "B", False, (120, 160), 6.0, 2.0), d / "bare.npz")
    img = write_folder(d / "img", stereo_sequence((120, 160), seed=31, disparity_px=6.0, step_px=(2.0, 0.0),
                                                  n_frames=6))
    assert visslam_main(["track", str(bare), str(img), "-o", str(d / "tracked.npz"), "-q"]) == 0
    return {"data": data, "scenario": scenario, "run": d / "run", "mc": d / "mc.npz", "bare": bare, "img": img,
            "tracked": d / "tracked.npz", "truth": truth, "dir": d}


def _base(prog: str, cmd: str, inputs: dict[str, Path], work: Path) -> list[str]:
    """A valid command line for ``cmd`` whose outputs go into ``work``."""
    data, scenario = str(inputs["data"]), str(inputs["scenario"])
    return {
        ("visslam", "info"): [data],
        ("visslam", "run"): [data, "-q", "-o", str(work / "out"), "--fix-extrinsic", "none"],
        ("visslam", "smooth"): [data, "-q", "-o", str(work / "out"), "--fix-extrinsic", "none",
                                "--max-rounds", "1", "--max-iterations", "3"],
        ("visslam", "doctor"): [data],
        ("visslam", "eval"): [str(inputs["run"]), "--truth", data, "--no-plots"],
        ("visslam", "montecarlo"): [scenario, "--runs", "2", "--mode", "predict", "--workers", "1", "-q",
                                    "-o", str(work / "mc.npz")],
        ("visslam", "compare"): [str(inputs["mc"])],
        ("visslam", "track"): [str(inputs["bare"]), str(inputs["img"]), "-q", "-o", str(work / "tracks.npz")],
        ("visslam", "features"): [str(inputs["tracked"]), data, "--plots", str(work / "plots"),
                                  "--images", str(inputs["img"])],
        ("visslam", "bench"): [data, "--repeats", "1", "--fix-extrinsic", "none"],
        ("visslam", "benchmark"): [data, "--truth", str(inputs["truth"]), "--rows", "predict", "--no-batch", "-q",
                                   "-o", str(work / "out"), "--fix-extrinsic", "none"],
        ("simgen", "generate"): [scenario, "-q", "-o", str(work / "gen.npz")],
        ("simgen", "preview"): [scenario, "-o", str(work / "preview.png")],
        ("simgen", "twin"): [data, "-o", str(work / "twin.toml"), "--iterations", "1"],
        ("simgen", "simcheck"): [data, "--twin", scenario, "--truth", str(inputs["truth"]), "--rows", "predict",
                                 "--no-batch", "-q", "--out", str(work / "out"), "--fix-extrinsic", "none"],
        ("simgen", "bench"): [scenario, "--repeats", "1"],
        ("simgen", "render"): [str(inputs["dir"] / "render.toml"), "-q", "-o", str(work / "img")],
        ("simgen", "bench-render"): [str(inputs["dir"] / "render.toml"), "--pairs", "1", "--repeats", "1"],
    }[(prog, cmd)]


def _with_option(argv: list[str], flag: str, value: str, aliases: list[str]) -> list[str]:
    """``argv`` with ``flag value`` replacing any default given for that option."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
            continue
        if a in aliases:
            skip = True
            continue
        out.append(a)
    return out + [f"{flag}={value}"]  # '=' so a value that starts with '-' is still the value


def _aliases(prog: str, cmd: str, flag: str) -> list[str]:
    parser = visslam_parser() if prog == "visslam" else simgen_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return next(a.option_strings for a in sub.choices[cmd]._actions if flag in a.option_strings)


def _call(prog: str, argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = (visslam_main if prog == "visslam" else simgen_main)(argv)
        except SystemExit as exc:  # argparse's own errors
            code = exc.code if isinstance(exc.code, int) else 2
    return code, err.getvalue()


def _tree(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


LANDMARK_KEYS = ("m_world", "landmark_covariance", "landmark_chart_coordinates", "landmark_chart_covariance",
                 "landmark_anchors")


# Monte Carlo keys where NaN means "not applicable" (documented in docs/input-checks.md): the NEES
# of a landmark a run never mapped, the RPE of a segment longer than the trajectory
NOT_APPLICABLE = ("landmark_nees", "landmark_chart_nees", "landmark_clean_nees", "rpe_translation_m",
                  "rpe_rotation_deg")


def _finite_outputs(work: Path) -> None:
    """Every float in every npz written is finite, except the rows of landmarks that were never
    mapped (NaN by design, flagged by ``landmark_initialized``) and NOT_APPLICABLE entries."""
    for f in work.rglob("*.npz"):
        with np.load(f, allow_pickle=False) as z:
            mapped = z["landmark_initialized"] if "landmark_initialized" in z.files else None
            for k in z.files:
                a = z[k]
                if a.dtype.kind != "f" or k in NOT_APPLICABLE:
                    continue
                if mapped is not None and k in LANDMARK_KEYS:
                    a = a[..., mapped] if a.shape[-1] == mapped.shape[0] else a[mapped]
                assert np.all(np.isfinite(a)), f"{f.name}:{k} has non-finite values"


@pytest.mark.parametrize("prog,cmd,flag", OPTIONS, ids=[f"{p}-{c}{f}" for p, c, f in OPTIONS])
@settings(max_examples=6, deadline=None)
@given(value=st.one_of(st.sampled_from(NASTY), st.text(max_size=6),
                       st.floats(allow_nan=True, allow_infinity=True).map(repr)))
@example(value="nan")
@example(value="-1")
@example(value="1e400")
def test_every_option_refuses_bad_values_in_one_line(inputs, tmp_path_factory, prog, cmd, flag, value):
    if "\x00" in value:  # the OS cannot pass a NUL in an argument
        return
    work = tmp_path_factory.mktemp("work")
    argv = [cmd] + _with_option(_base(prog, cmd, inputs, work), flag, value, _aliases(prog, cmd, flag))
    before = _tree(work)
    with contextlib.chdir(work):  # relative output names land in the work folder
        code, err = _call(prog, argv)
    assert "Traceback" not in err, err
    assert code in (0, 2), (argv, code, err)
    if code == 2:
        errors = [line for line in err.splitlines() if "error:" in line]
        assert len(errors) == 1, err
        assert errors[0].startswith(f"{prog} {cmd}: error:"), err
        others = [line for line in err.splitlines() if line not in errors and not line.startswith(("usage:", " "))]
        assert others == [], err  # besides argparse's usage, nothing but the one error line
        names = set(_aliases(prog, cmd, flag)) | ({one_line(value.strip())} if value.strip() else set())
        assert any(n in errors[0] for n in names) or _names_a_file_key(errors[0]), err
        assert _tree(work) == before, f"left behind: {_tree(work) - before}"
    else:
        _finite_outputs(work)


def _names_a_file_key(line: str) -> bool:
    """An error about a value read from a file (a --config file's key) names that file's key."""
    return "'" in line and ("toml" in line or "npz" in line)
