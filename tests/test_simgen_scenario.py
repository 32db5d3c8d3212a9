"""Scenario files: presets load, bad files give one clear error naming file, field and range."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from simgen.errors import ScenarioError
from simgen.scenario import SECTIONS, load_scenario, parse_scenario
from visslam.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
PRESETS = sorted((ROOT / "scenarios").glob("*.toml"))


def test_the_presets_are_there_and_load():
    names = {p.stem for p in PRESETS}
    assert {"kitti03_like", "kitti10_like", "urban_canyon", "loop_small", "aerial_3d"} <= names
    for p in PRESETS:
        s = load_scenario(p)
        assert s.source == str(p) and s.text == p.read_text()


def test_kitti_presets_are_sized_like_the_real_files():
    k03, k10 = (
        load_scenario(ROOT / "scenarios/kitti03_like.toml"),
        load_scenario(ROOT / "scenarios/kitti10_like.toml"),
    )
    assert k03.trajectory.n_frames == 1010 and k10.trajectory.n_frames == 3026
    assert (k03.camera.fx, k03.camera.cx, k03.camera.cy, k03.camera.baseline_m) == (
        552.554261,
        682.049453,
        238.769549,
        0.6,
    )
    assert k10.landmarks.urban_canyon and k10.landmarks.occlusion


BAD = [
    ("[camera]\nfxx = 1.0\n", "camera.fxx", "unknown field"),
    ("[cameras]\n", "cameras", "unknown field or section"),
    ("[camera]\nfx = -3.0\n", "camera.fx", "(0, 1000000]"),
    ('[camera]\nfx = "big"\n', "camera.fx", "must be a number"),
    ("[camera]\nwidth_px = 12.5\n", "camera.width_px", "an integer in [16, 100000]"),
    ("[camera]\noutlier_fraction = 0.95\n", "camera.outlier_fraction", "[0, 0.9]"),
    ("[camera]\nnoise_sigma_px = [1.0, 2.0]\n", "camera.noise_sigma_px", "list of 4 numbers"),
    ("[camera]\nimu_R_cam = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\n", "camera.imu_R_cam", "rotation matrix"),
    ("[camera]\nmin_depth_m = 10.0\nmax_range_m = 5.0\n", "camera.max_range_m", "> min_depth_m"),
    ("[imu]\nnoise_sigma_w = -0.1\n", "imu.noise_sigma_w", "[0, 10]"),
    ('[trajectory]\nkind = "spiral"\n', "trajectory.kind", "one of 'drive'"),
    ("[trajectory]\nn_frames = 1\n", "trajectory.n_frames", "[2, 300000]"),
    (
        "[trajectory]\nrate_hz = 10.0\ntimestamp_jitter_s = 0.05\n",
        "trajectory.timestamp_jitter_s",
        "[0, 0.03]",
    ),
    (
        '[trajectory]\nkind = "waypoints"\nwaypoints_m = [[0, 0]]\n',
        "trajectory.waypoints_m",
        "at least 2 rows",
    ),
    ('[trajectory]\nkind = "waypoints"\n', "trajectory.waypoints_m", "at least 2 points"),
    (
        '[trajectory]\nkind = "waypoints"\nwaypoints_m = [[1, 1], [1, 1]]\n',
        "trajectory.waypoints_m",
        "must differ",
    ),
    (
        '[trajectory]\nkind = "drive"\nprofile = [[0, 5, 0], [0, 6, 0]]\n',
        "trajectory.profile",
        "strictly increasing",
    ),
    ("[trajectory]\ncorner_radius_m = 30.0\n", "trajectory.corner_radius_m", "min(block_length_m"),
    ("[landmarks]\nlateral_m = [30.0, 3.0]\n", "landmarks.lateral_m", "min <= max"),
    ('[landmarks]\nmesh_file = "nowhere.obj"\n', "landmarks.mesh_file", "no such mesh file"),
    ("[landmarks]\npoints_m = [[1, 2]]\n", "landmarks.points_m", "rows of 3 numbers"),
    ("[tracks]\ndropout_probability = 1.0\n", "tracks.dropout_probability", "[0, 1)"),
    ('[output]\nformat = "C"\n', "output.format", "one of 'A', 'B'"),
    ("seed = -1\n", "seed", "[0, 9223372036854775807]"),
    ("seed = 1\nseed = 2\n", None, "not valid TOML"),
    ("this is plain text, not a scenario\n", None, "not valid TOML (Expected '=' after a key"),
    (
        "[landmarks]\nfar_density_per_m = 0.1\nfar_max_range_m = 0.5\n",
        "landmarks.far_max_range_m",
        "> camera.min_depth_m = 1.0",
    ),
    ("[landmarks]\nfar_lateral_m = 100.0\n", "landmarks.far_lateral_m", "[min, max] with min <= max"),
    ("[tracks]\ndropout_variation = -0.5\n", "tracks.dropout_variation", "[0, 10]"),
    ("trajectory = 3\n", "trajectory", "must be a table"),
]


@pytest.mark.parametrize("text,field,needle", BAD)
def test_bad_scenarios_name_file_field_and_range(tmp_path, text, field, needle):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    msg = str(info.value)
    assert isinstance(info.value, ConfigError)
    assert msg.startswith(str(path)), msg
    if field is not None:
        assert f"field '{field}'" in msg and info.value.field == field
    assert needle in msg, msg
    assert "\n" not in msg


def test_unreadable_files(tmp_path):
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")
    p = tmp_path / "latin1.toml"
    p.write_bytes(b"seed = 1 # \xff\n")
    with pytest.raises(ScenarioError, match="cannot be read"):
        load_scenario(p)


def test_a_mesh_file_that_is_not_a_mesh_fails_at_generation(tmp_path):
    from simgen.generate import generate

    (tmp_path / "junk.stl").write_bytes(b"this is not a mesh")
    (tmp_path / "s.toml").write_text('[landmarks]\nmesh_file = "junk.stl"\n[trajectory]\nn_frames = 5\n')
    with pytest.raises(ScenarioError, match="landmarks.mesh_file"):
        generate(load_scenario(tmp_path / "s.toml"))


def test_every_field_is_documented_with_its_range():
    doc = (ROOT / "docs" / "scenarios.md").read_text()
    for section, cls in SECTIONS.items():
        assert f"`[{section}]`" in doc
        for f in dataclasses.fields(cls):
            assert f"| `{f.name}` |" in doc, f"{section}.{f.name} missing from docs/scenarios.md"
            assert f.metadata["spec"].range_text() in doc


def test_field_reference_in_the_docs_is_up_to_date():
    from simgen.scenario import DOCS_MARKER, fields_markdown

    doc = (ROOT / "docs" / "scenarios.md").read_text()
    assert doc.split(DOCS_MARKER)[1].strip() == fields_markdown().strip()


def test_defaults_are_valid_and_frozen():
    s = parse_scenario("", "<empty>")
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.camera.fx = 1.0  # type: ignore[misc]
