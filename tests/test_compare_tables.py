"""``visslam compare`` across estimators x scenarios: the table as CSV, Markdown and LaTeX, box and
violin plots, labels, and the one-line errors. The studies are synthetic (NEES drawn from chi2,
ten times too large for the "overconfident" estimator: far outside every interval here), saved
as ``visslam montecarlo --out`` saves them, so no filter runs."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from visslam.cli.main import main
from visslam.eval.montecarlo import MonteCarloResult, save_montecarlo
from visslam.io.tables import to_latex, to_markdown


def study(scenario: str, label: str, scale: float, seed: int, runs: int = 20, frames: int = 30) -> MonteCarloResult:
    rng = np.random.default_rng(seed)
    pose = np.stack([rng.chisquare(6, (runs, frames)), rng.chisquare(3, (runs, frames)),
                     rng.chisquare(3, (runs, frames))], axis=1) * scale
    pose[:, :, 0] = np.nan  # frame 0 is exact
    L = 15 * runs
    return MonteCarloResult(
        scenario=f"/somewhere/{scenario}.toml", mode="slam", scenario_seed=seed, map_seed=seed,
        timestamps_s=np.arange(frames) * 0.1, seeds=np.arange(runs), pose_nees=pose,
        landmark_nees=scale * rng.chisquare(3, L), landmark_run=np.repeat(np.arange(runs), 15),
        nis=rng.chisquare(4, 40 * runs), nis_run=np.repeat(np.arange(runs), 40),
        ate_position_m=scale * rng.uniform(0.1, 0.2, runs), ate_rotation_deg=rng.uniform(0.5, 1.0, runs),
        segments_m=np.array([10.0]), rpe_translation_m=np.zeros((runs, 1)), rpe_rotation_deg=np.zeros((runs, 1)),
        n_rejected=np.zeros(runs, np.int64), n_skipped=np.zeros(runs, np.int64), filter_time_s=np.zeros(runs),
        total_time_s=np.zeros(runs), wall_time_s=1.0, gate_probability=None,
        info={"label": label, "filter": "external", "landmark_chart": "cartesian"})


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("studies")
    out = []
    for i, scen in enumerate(("loop_small", "kitti03_like")):
        for j, (label, scale) in enumerate((("student", 1.0), ("overconfident", 10.0))):
            out.append(save_montecarlo(study(scen, label, scale, 10 * i + j), d / f"{scen}_{label}.npz"))
    return out


def test_csv_has_one_row_per_estimator_and_scenario(files, capsys):
    assert main(["compare", *map(str, files), "--format", "csv"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert [(r["scenario"], r["estimator"]) for r in rows] == [
        ("loop_small", "student"), ("loop_small", "overconfident"),
        ("kitti03_like", "student"), ("kitti03_like", "overconfident")]
    for r in rows:
        want = "consistent" if r["estimator"] == "student" else "optimistic"
        assert {r[f"{q}_verdict"] for q in ("pose", "position", "rotation", "landmark")} == {want}
        assert r["nis_verdict"] == "consistent" and int(r["runs"]) == 20 and int(r["frames"]) == 30
        assert float(r["pose_lo"]) < float(r["pose_hi"])
        assert float(r["ate_position_mean_m"]) > 0


def test_markdown_and_latex_tables(files, capsys):
    assert main(["compare", *map(str, files), "--format", "md"]) == 0
    md = capsys.readouterr().out.splitlines()
    assert md[0].startswith("| scenario | estimator | runs | ATE [m] |") and md[1].startswith("|---|---|---:|")
    assert len(md) == 2 + 4 and "| kitti03_like | overconfident | 20 |" in md[5] and " optimistic [" in md[5]
    assert main(["compare", *map(str, files), "--format", "tex"]) == 0
    tex = capsys.readouterr().out
    assert tex.startswith("\\begin{tabular}{llrrrlllll}\n\\toprule\n") and tex.endswith("\\bottomrule\n\\end{tabular}\n")
    assert "loop\\_small & student & 20 &" in tex and tex.count("\\\\\n") == 1 + 4


def test_table_files_take_their_format_from_the_suffix(files, tmp_path):
    paths = [tmp_path / "t.csv", tmp_path / "t.md", tmp_path / "t.tex"]
    args = ["compare", *map(str, files)]
    for p in paths:
        args += ["--table", str(p)]
    assert main(args) == 0
    assert paths[0].read_text().startswith("scenario,estimator,runs,frames,")
    assert paths[1].read_text().startswith("| scenario |")
    assert paths[2].read_text().startswith("\\begin{tabular}")


def test_the_text_output_groups_studies_by_scenario_with_labels(files, capsys):
    assert main(["compare", *map(str, files[:2]), "--label", "mine", "--label", "theirs"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("loop_small: 2 studies;") and "mine (20 runs)" in out and "theirs (20 runs)" in out
    assert main(["compare", *map(str, files)]) == 0
    out = capsys.readouterr().out
    assert "loop_small: 2 studies;" in out and "\n\nkitti03_like: 2 studies;" in out


def test_bad_requests_are_one_line_and_write_nothing(files, tmp_path, capsys):
    bad = tmp_path / "t.xlsx"
    assert main(["compare", *map(str, files), "--table", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "t.xlsx: unknown table format '.xlsx'" in err and len(err.splitlines()) == 1 and not bad.exists()
    assert main(["compare", *map(str, files), "--label", "one"]) == 2
    assert "--label given 1 times for 4 studies" in capsys.readouterr().err
    assert main(["compare", *map(str, files), "--plot", str(tmp_path / "a.png")]) == 2
    assert "--plot draws one scenario, got 2" in capsys.readouterr().err and not (tmp_path / "a.png").exists()


def test_the_same_scenario_at_two_lengths_is_refused(tmp_path, capsys):
    a = save_montecarlo(study("loop_small", "a", 1.0, 1, frames=30), tmp_path / "a.npz")
    b = save_montecarlo(study("loop_small", "b", 1.0, 2, frames=40), tmp_path / "b.npz")
    assert main(["compare", str(a), str(b)]) == 2
    assert "studies of loop_small differ in length (frames [30, 40])" in capsys.readouterr().err


@pytest.mark.slow
def test_box_and_violin_plots_are_written(files, tmp_path):
    box, violin = tmp_path / "box.png", tmp_path / "violin.png"
    assert main(["compare", *map(str, files), "--box", str(box), "--violin", str(violin), "--format", "csv"]) == 0
    for png in (box, violin):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_cells_are_escaped():
    md = to_markdown(["a|b", "n"], [["x|y", 1.5], ["z", float("nan")]])
    assert "a\\|b" in md and "x\\|y" in md and "| z | - |" in md
    tex = to_latex(["name", "n"], [["a_b & 50%", 2]])
    assert "a\\_b \\& 50\\%" in tex and tex.startswith("\\begin{tabular}{lr}")
