"""``python -m tests.studies.tracker_like_preset TRACKS.npz -o scenarios/tracker_like.toml``

Writes the ``tracker_like`` preset: ``scenarios/canyon_kitti.toml`` with ``[camera]
noise_sigma_px = 0``, the ``[track_errors]`` that :func:`simgen.fit_tracks.fit_track_errors`
(method ``"landmarks"``) fits to ``TRACKS.npz`` and ``[camera] outlier_fraction`` =
:func:`simgen.fit_tracks.first_match_outlier_fraction` of it (the stereo match's gross errors), the output of ``visslam track`` on the rendered
canyon_kitti (docs/track-errors.md gives the commands). Every number of the section is the fit's:
regenerate rather than edit. Uses the file's depth-map truth by design (a study).
"""

from __future__ import annotations

import argparse
import re
from dataclasses import fields
from pathlib import Path

from simgen.fit_tracks import first_match_outlier_fraction, fit_track_errors
from simgen.scenario import load_scenario, override, parse_scenario
from simgen.scenario_text import section_text
from visslam.io.npz import load_dataset

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "scenarios" / "canyon_kitti.toml"
HEADER = """\
# canyon_kitti with tracker-like errors: [track_errors] fitted (simgen.fit_tracks.fit_track_errors,
# method "landmarks") to `visslam track` on `simgen render scenarios/canyon_kitti.toml --frames 0:120`,
# against the depth-map truth; the white part replaces [camera] noise_sigma_px (0 here), the first
# stereo matches' gross errors set outlier_fraction (simgen.fit_tracks.first_match_outlier_fraction). Written by
# `python -m tests.studies.tracker_like_preset TRACKS.npz -o scenarios/tracker_like.toml`: regenerate,
# do not edit. See docs/track-errors.md for the commands, the fit and its mismatch rates by track age.
"""


def preset_text(tracks: Path) -> str:
    d = load_dataset(tracks)
    fit = fit_track_errors(d, None, method="landmarks")
    outliers = float(f"{first_match_outlier_fraction(d):.4g}")
    body = [line for line in BASE.read_text().splitlines() if not line.startswith("#")]
    text = re.sub(r"(?m)^noise_sigma_px = .*$", "noise_sigma_px = 0.0", "\n".join(body).strip())
    text = re.sub(r"(?m)^outlier_fraction = .*$", f"outlier_fraction = {outliers}", text)
    text = HEADER + text + "\n\n" + section_text("track_errors", fit) + "\n"
    base = override(load_scenario(BASE), camera__noise_sigma_px=0.0, camera__outlier_fraction=outliers)
    got = parse_scenario(text, "<tracker_like>")
    same = [f.name for f in fields(base) if f.name not in ("source", "text", "base_dir", "track_errors")
            and getattr(got, f.name) != getattr(base, f.name)]
    if same or got.track_errors != fit:  # the text edit must change nothing else
        raise SystemExit(f"tracker_like_preset: the written scenario differs from canyon_kitti + the fit in {same}")
    return text


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m tests.studies.tracker_like_preset",
                                 description=__doc__.split("\n\n")[1].split(":")[0])
    ap.add_argument("tracks", type=Path)
    ap.add_argument("-o", "--output", type=Path, required=True)
    args = ap.parse_args(argv)
    text = preset_text(args.tracks)
    tmp = args.output.with_suffix(".tmp")
    tmp.write_text(text)
    tmp.replace(args.output)
    print(text.split("[track_errors]")[1].strip())
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
