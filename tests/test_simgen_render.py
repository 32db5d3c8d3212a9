"""simgen render: exact depth, the course's projection model, stereo disparity, determinism,
the same poses as generate, the image-folder contract and the CLI's refusals, trackable images."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from simgen.cli import main
from simgen.generate import generate, stereo_camera
from simgen.render import raycast, texture
from simgen.render.frame import render_pair
from simgen.render.raycast import Raycaster
from simgen.render.scene import scene_from_meshes
from simgen.render.sequence import RenderOptions, prepare, render_frame
from simgen.render.writer import read_depth
from simgen.scenario import load_scenario, override
from visslam.core import se3
from visslam.core.stereo import StereoCamera, observe

ROOT = Path(__file__).resolve().parents[1]
PRESET = ROOT / "scenarios" / "canyon_kitti.toml"
W, H = 160, 120
K_SMALL = np.array([[110.0, 0.0, 79.3], [0.0, 110.0, 60.2], [0.0, 0.0, 1.0]])
BASELINE = 0.54


def small_text(n_frames: int = 12) -> str:
    """The preset shrunk to 160 x 120 and a few frames (same street, scaled intrinsics)."""
    text = PRESET.read_text()
    for old, new in [
        ("n_frames = 400", f"n_frames = {n_frames}"),
        ("width_px = 1241", f"width_px = {W}"),
        ("height_px = 376", f"height_px = {H}"),
        ("fx = 552.554", "fx = 71.2"),
        ("fy = 552.554", "fy = 71.2"),
        ("cx = 620.0", "cx = 79.5"),
        ("cy = 187.5", "cy = 59.5"),
    ]:
        assert old in text, old
        text = text.replace(old, new)
    return text


@pytest.fixture()
def small(tmp_path) -> Path:
    p = tmp_path / "small.toml"
    p.write_text(small_text())
    return p


def rig(t_cam=(0.3, -0.1, 0.5)) -> StereoCamera:
    """A rig with the scenario default rotation (optical z along IMU x) and an offset."""
    imu_T_cam = np.eye(4)
    imu_T_cam[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
    imu_T_cam[:3, 3] = t_cam
    return StereoCamera(K=K_SMALL, baseline_m=BASELINE, imu_T_cam=imu_T_cam)


def pose(rng: np.random.Generator) -> np.ndarray:
    """A random world_T_imu (4, 4)."""
    T = np.eye(4)
    T[:3, :3] = se3.exp(np.concatenate([np.zeros(3), rng.uniform(-1.0, 1.0, 3)]))[:3, :3]
    T[:3, 3] = rng.uniform(-50.0, 50.0, 3)
    return T


def quad(corners_cam: np.ndarray, world_T_cam: np.ndarray) -> trimesh.Trimesh:
    """Two triangles of the quadrilateral with corners (4, 3) in the camera frame."""
    v = corners_cam @ world_T_cam[:3, :3].T + world_T_cam[:3, 3]
    return trimesh.Trimesh(vertices=v, faces=[[0, 1, 2], [0, 2, 3]], process=False)


def fronto_parallel(z: float, half: float, world_T_cam: np.ndarray, x0: float = 0.0, y0: float = 0.0):
    c = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return quad(c + [x0, y0, 0.0], world_T_cam)


def render(meshes, world_T_cam, ground=None, use_embree=None, size=(W, H), K=K_SMALL):
    caster = Raycaster(scene_from_meshes(meshes, ground), use_embree)
    return render_pair(caster, world_T_cam, K, BASELINE, size[0], size[1], texture_seed=4)


@settings(max_examples=8)
@given(z=st.floats(1.5, 80.0), seed=st.integers(0, 2**31))
def test_a_fronto_parallel_plane_has_exact_depth(z, seed):
    rng = np.random.default_rng(seed)
    cam = rig()
    world_T_cam = pose(rng) @ cam.imu_T_cam
    out = render([fronto_parallel(z, 10.0 * z, world_T_cam)], world_T_cam)
    np.testing.assert_allclose(out.depth_m, z, rtol=0, atol=1e-6)
    np.testing.assert_allclose(out.right_depth_m, z, rtol=0, atol=1e-6)


def test_the_depth_of_a_point_is_where_the_course_model_projects_it():
    """A tilted plane: inverse depth is affine in (u, v), so its bilinear interpolation at the
    course projection ``z = M pi(cam_T_imu world_T_imu^-1 m)`` of a point on the plane must give
    that point's depth (a half-pixel or K slip would not)."""
    rng = np.random.default_rng(3)
    cam = rig()
    world_T_imu = pose(rng)
    world_T_cam = world_T_imu @ cam.imu_T_cam
    n_cam = np.array([0.35, -0.25, -1.0])
    n_cam /= np.linalg.norm(n_cam)
    centre = np.array([0.0, 0.0, 12.0])
    e1 = np.cross(n_cam, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n_cam, e1)
    corners = centre + 200.0 * np.array([e1 + e2, -e1 + e2, -e1 - e2, e1 - e2])
    out = render([quad(corners, world_T_cam)], world_T_cam)
    assert np.all(out.depth_m > 0)
    pts_cam = centre + rng.uniform(-4.0, 4.0, (50, 1)) * e1 + rng.uniform(-3.0, 3.0, (50, 1)) * e2
    m_world = pts_cam @ world_T_cam[:3, :3].T + world_T_cam[:3, 3]
    z = observe(cam, world_T_imu, m_world)
    inside = (z[:, 0] > 0) & (z[:, 0] < W - 1) & (z[:, 1] > 0) & (z[:, 1] < H - 1) & (z[:, 2] > 0)
    assert inside.sum() > 20

    def inv_depth_at(depth, u, v):
        i0, j0 = np.floor(u).astype(int), np.floor(v).astype(int)
        fu, fv = u - i0, v - j0
        inv = 1.0 / depth
        return (
            inv[j0, i0] * (1 - fu) * (1 - fv)
            + inv[j0, i0 + 1] * fu * (1 - fv)
            + inv[j0 + 1, i0] * (1 - fu) * fv
            + inv[j0 + 1, i0 + 1] * fu * fv
        )

    zi, pc = z[inside], pts_cam[inside]
    np.testing.assert_allclose(1.0 / inv_depth_at(out.depth_m, zi[:, 0], zi[:, 1]), pc[:, 2], rtol=1e-9)
    # the right view: the same point at (uR, vR), depth unchanged (same rotation)
    np.testing.assert_allclose(1.0 / inv_depth_at(out.right_depth_m, zi[:, 2], zi[:, 3]), pc[:, 2], rtol=1e-9)


def test_a_marker_covers_exactly_the_pixel_centres_its_projection_covers():
    """A nearer square in front of a far wall: in both views the pixels at the marker's depth
    are exactly those whose centre (u = column, v = row) lies inside its projected corners."""
    cam = rig()
    world_T_imu = pose(np.random.default_rng(8))
    world_T_cam = world_T_imu @ cam.imu_T_cam
    zm = 9.0
    marker = np.array([[-1.3, -0.9, zm], [1.1, -0.9, zm], [1.1, 0.8, zm], [-1.3, 0.8, zm]])
    wall = fronto_parallel(30.0, 500.0, world_T_cam)
    out = render([quad(marker, world_T_cam), wall], world_T_cam)
    z = observe(cam, world_T_imu, marker @ world_T_cam[:3, :3].T + world_T_cam[:3, 3])
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    for depth, cu in ((out.depth_m, 0), (out.right_depth_m, 2)):
        lo_u, hi_u = z[:, cu].min(), z[:, cu].max()
        lo_v, hi_v = z[:, cu + 1].min(), z[:, cu + 1].max()
        assert min(abs(lo_u - np.round(lo_u)), abs(hi_u - np.round(hi_u))) > 0.05  # edges off the centres
        expected = (u > lo_u) & (u < hi_u) & (v > lo_v) & (v < hi_v)
        np.testing.assert_array_equal(np.isclose(depth, zm, atol=1e-9), expected)
        np.testing.assert_allclose(depth[~expected], 30.0, atol=1e-9)


@pytest.mark.parametrize("disparity", [6, 12, 24])
def test_the_right_image_is_the_left_shifted_by_an_integer_disparity(disparity):
    """Texture is a function of the surface point: at depth z = fx b / d the right pixel (u, v)
    sees the point the left pixel (u + d, v) sees. The grey differs only through the
    view-dependent anti-aliasing, so the mean absolute difference is near 0 at shift d, and
    equal on both sides of it (a shift off by 0.05 px would tilt the two sides by ~10 %)."""
    cam = rig()
    world_T_cam = pose(np.random.default_rng(5)) @ cam.imu_T_cam
    z = K_SMALL[0, 0] * BASELINE / disparity
    out = render([fronto_parallel(z, 200.0, world_T_cam)], world_T_cam)

    def sad(shift):
        return float(np.abs(out.right[:, 30:-30] - out.left[:, 30 + shift : W - 30 + shift]).mean())

    below, at, above = sad(disparity - 1), sad(disparity), sad(disparity + 1)
    assert at < 0.25 * min(below, above), (below, at, above)
    assert abs(above - below) < 0.05 * min(above, below), (below, at, above)


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_the_right_image_is_the_left_shifted_by_a_subpixel_disparity(seed):
    """A textured fronto-parallel plane at depth z: right(u) = left(u + fx b / z) by phase
    correlation (whose own sub-pixel estimate is good to about a tenth of a pixel here)."""
    from simgen.render.shade import finish

    cam = rig()
    world_T_cam = pose(np.random.default_rng(seed)) @ cam.imu_T_cam
    size = (256, 128)
    K = np.array([[300.0, 0.0, 127.5], [0.0, 300.0, 63.5], [0.0, 0.0, 1.0]])
    window = cv2.createHanningWindow(size, cv2.CV_64F)
    for z in (11.0, 23.7):
        out = render([fronto_parallel(z, 200.0, world_T_cam)], world_T_cam, size=size, K=K)
        left = finish(out.left, 1.5, 0.0, None).astype(np.float64)
        right = finish(out.right, 1.5, 0.0, None).astype(np.float64)
        (dx, dy), response = cv2.phaseCorrelate(left, right, window)
        disparity = K[0, 0] * BASELINE / z
        assert response > 0.5
        assert dx == pytest.approx(-disparity, abs=0.1), f"z {z}: shift {dx:.3f}, disparity {disparity:.3f}"
        assert abs(dy) < 0.15


@pytest.mark.slow
def test_the_triangle_intersector_fallback_renders_the_same(capsys):
    cam = rig()
    world_T_cam = pose(np.random.default_rng(2)) @ cam.imu_T_cam
    meshes = [
        fronto_parallel(12.0, 2.0, world_T_cam, x0=-1.0),
        fronto_parallel(20.0, 50.0, world_T_cam),
        trimesh.creation.box(
            extents=(1.0, 2.0, 3.0), transform=world_T_cam @ se3.exp([0.5, 0, 8, 0.3, 0.2, 0])
        ),
    ]
    raycast._warned = False
    fast = render(meshes, world_T_cam, size=(40, 30))
    slow = render(meshes, world_T_cam, use_embree=False, size=(40, 30))
    slow_again = render(meshes, world_T_cam, use_embree=False, size=(40, 30))
    assert Raycaster(scene_from_meshes(meshes, None)).engine == "embree"
    err = capsys.readouterr().err
    assert err.count("embreex not available") == 1, err  # said once, not per call
    agree = np.isclose(fast.depth_m, slow.depth_m, rtol=1e-9)
    assert agree.mean() > 0.97  # float32 embree vs exact: only triangle edges may differ
    np.testing.assert_allclose(fast.left[agree], slow.left[agree], atol=1e-3)
    np.testing.assert_array_equal(slow.left, slow_again.left)


def test_octaves_fade_below_two_pixels_per_cell():
    cell = texture.CELL_M[0]
    w = texture.octave_weight(cell, np.array([cell / 1.0, cell / 2.0, cell / 3.0, cell / 4.0, cell / 9.0]))
    np.testing.assert_allclose(w, [0.0, 0.0, 0.5, 1.0, 1.0], atol=1e-6)
    # far away every octave is faded: the albedo tends to one flat grey, no flicker
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-100, 100, 1000), rng.uniform(-100, 100, 1000)
    salt = np.full(1000, 12345, dtype=np.uint32)
    shift = np.zeros(1000, dtype=np.float32)
    far = texture.albedo(a, b, salt, shift, np.full(1000, 10.0))
    near = texture.albedo(a, b, salt, shift, np.full(1000, 0.01))
    assert np.ptp(far) < 1e-6 and np.std(near) > 0.1


def test_the_poses_are_generates_ground_truth():
    s = override(load_scenario(PRESET), trajectory__n_frames=40, camera__mirror_stored_extrinsic=True)
    for seed, map_seed in ((12, None), (5, 77)):
        setup = prepare(s, seed, map_seed)
        d = generate(s, seed, map_seed=map_seed)
        np.testing.assert_array_equal(setup.world_T_imu, d.ground_truth.world_T_imu)
        np.testing.assert_array_equal(setup.timestamps_s, d.timestamps_s)
        true_rig = stereo_camera(s.camera)  # not the mirrored one the file stores
        assert not np.allclose(d.camera.imu_T_cam, true_rig.imu_T_cam)
        np.testing.assert_array_equal(setup.camera.imu_T_cam, true_rig.imu_T_cam)
        np.testing.assert_allclose(setup.world_T_cam, d.ground_truth.world_T_imu @ true_rig.imu_T_cam)


@pytest.mark.slow
def test_surface_landmarks_of_generate_lie_on_the_rendered_surfaces():
    """generate's mesh-surface landmarks that frame k sees have the rendered depth at their
    observed pixel (noise-free dataset): same world, same poses, same projection."""
    from simgen.scenario import noiseless

    s = noiseless(override(load_scenario(PRESET), trajectory__n_frames=30))
    d = generate(s)
    setup = prepare(s, s.seed)
    o = d.observations
    k = 20
    sel = o.frame == k
    z = o.z_px[sel]
    m = d.ground_truth.m_world[o.landmark[sel]]
    q = (se3.inverse(setup.world_T_cam[k]) @ np.c_[m, np.ones(len(m))].T).T
    depth = render_frame(setup, s, k).depth_m
    i, j = np.rint(z[:, 0]).astype(int), np.rint(z[:, 1]).astype(int)
    rendered = depth[j, i]
    # a point seen at the nearest pixel centre lies on a surface within that pixel's footprint
    close = np.abs(rendered - q[:, 2]) < 0.02 * q[:, 2] + 0.05
    assert sel.sum() > 30 and close.mean() > 0.9, (sel.sum(), close.mean())


def listing(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def test_render_writes_exactly_the_range_and_the_manifest(small, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["render", str(small), "-o", str(out), "--frames", "3:6", "-q"]) == 0
    names = [f"{k:06d}" for k in (3, 4, 5)]
    expected = sorted(
        [f"{sub}/{n}.png" for sub in ("left", "right") for n in names]
        + [f"depth/{n}.npz" for n in names]
        + ["render.json"]
    )
    assert listing(out) == expected
    m = json.loads((out / "render.json").read_text())
    assert m["format"] == "simgen-render/1" and m["frames"] == [3, 6] and m["n_frames"] == 12
    assert (m["width_px"], m["height_px"], m["seed"]) == (W, H, 12)
    assert m["K"] == [[71.2, 0.0, 79.5], [0.0, 71.2, 59.5], [0.0, 0.0, 1.0]] and m["baseline_m"] == 0.54
    img = cv2.imread(str(out / "left/000004.png"), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint8 and img.shape == (H, W)
    depth = read_depth(out / "depth/000004.npz")
    assert depth.dtype == np.float32 and depth.shape == (H, W)
    s = load_scenario(small)
    exact = render_frame(prepare(s, 12), s, 4).depth_m
    np.testing.assert_array_equal(depth, exact.astype(np.float32))
    assert np.all(depth[exact == 0] == 0) and depth.max() > 0
    assert "frames 3:6 of 12" in capsys.readouterr().out


@pytest.mark.slow
def test_images_are_deterministic_and_noise_follows_the_seed(small, tmp_path):
    def files(name, *extra):
        out = tmp_path / name
        assert main(["render", str(small), "-o", str(out), "--frames", "2:4", "-q", *extra]) == 0
        return {n: (out / n).read_bytes() for n in listing(out) if n != "render.json"}

    a = files("a", "--map-seed", "4", "--seed", "1")
    assert a == files("b", "--map-seed", "4", "--seed", "1")
    other = files("c", "--map-seed", "4", "--seed", "2")  # same world, other image noise
    assert all(other[n] != a[n] for n in a if n.endswith(".png"))
    assert all(other[n] == a[n] for n in a if n.endswith(".npz"))
    clean = [files(f"d{s}", "--map-seed", "4", "--seed", s, "--noise", "0") for s in ("1", "2")]
    assert clean[0] == clean[1]  # without noise the seed changes nothing once the world is fixed
    retextured = files("t", "--map-seed", "4", "--seed", "1", "--texture-seed", "99")
    assert all(retextured[n] != a[n] for n in a if n.endswith(".png"))
    assert all(retextured[n] == a[n] for n in a if n.endswith(".npz"))  # same geometry
    # a frame is the same whatever range it is rendered in
    wide = files("e", "--map-seed", "4", "--seed", "1", "--frames", "0:5")
    assert {n: wide[n] for n in a} == a


def test_noise_has_the_requested_sigma(small, tmp_path):
    s = load_scenario(small)
    setup = prepare(s, 12)
    from simgen.render.sequence import final_images

    pair = render_frame(setup, s, 1)
    clean, _ = final_images(pair, 12, 1, RenderOptions(noise_sigma_grey=0.0, blur_sigma_px=0.0))
    noisy, _ = final_images(pair, 12, 1, RenderOptions(noise_sigma_grey=3.0, blur_sigma_px=0.0))
    r = noisy.astype(float) - clean
    unclipped = (clean > 20) & (clean < 235)
    assert np.std(r[unclipped]) == pytest.approx(np.sqrt(3.0**2 + 1 / 12), rel=0.05)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--frames", "5:2"], "--frames"),
        (["--frames", "abc"], "--frames"),
        (["--frames", "0:13"], "--frames"),
        (["--frames=-1:3"], "--frames"),
    ],
)
def test_bad_frames_are_one_line_and_leave_nothing(small, tmp_path, capsys, args, needle):
    out = tmp_path / "r"
    assert main(["render", str(small), "-o", str(out), "-q", *args]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err, err
    assert not out.exists()


def test_bad_scenario_or_output_is_one_line_and_leaves_nothing(small, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["render", str(tmp_path / "missing.toml"), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "missing.toml" in err, err
    assert not out.exists()
    a_file = tmp_path / "taken"
    a_file.write_bytes(b"keep me")
    assert main(["render", str(small), "-o", str(a_file), "-q", "--frames", "0:1"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "taken" in err and "not a directory" in err, err
    assert a_file.read_bytes() == b"keep me"
    # a folder that holds a rendering is not rendered over without --overwrite
    assert main(["render", str(small), "-o", str(out), "-q", "--frames", "0:1"]) == 0
    before = listing(out)
    assert main(["render", str(small), "-o", str(out), "-q", "--frames", "1:2"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "--overwrite" in err, err
    assert listing(out) == before
    assert main(["render", str(small), "-o", str(out), "-q", "--frames", "1:2", "--overwrite"]) == 0


def test_a_failure_mid_rendering_leaves_no_partial_file_and_no_manifest(small, tmp_path, monkeypatch):
    from simgen.render import writer

    calls = {"n": 0}
    real = writer.depth_bytes

    def flaky(depth):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full")
        return real(depth)

    monkeypatch.setattr(writer, "depth_bytes", flaky)
    out = tmp_path / "r"
    assert main(["render", str(small), "-o", str(out), "-q", "--frames", "0:5"]) == 2
    files = listing(out)
    assert "render.json" not in files  # the manifest only follows a complete rendering
    assert not [f for f in files if f.endswith(".tmp") or "/." in f]  # no temporaries left behind
    for f in files:  # whatever is there is complete
        if f.endswith(".png"):
            assert cv2.imread(str(out / f), cv2.IMREAD_UNCHANGED).shape == (H, W)
        else:
            assert read_depth(out / f).shape == (H, W)
    assert "depth/000002.npz" not in files


def test_every_preset_scene_renders_something(tmp_path):
    """Every preset gets a ground (no canyon or mesh needed): some pixels hit a surface."""
    for p in sorted((ROOT / "scenarios").glob("*.toml")):
        s = override(load_scenario(p), trajectory__n_frames=5, camera__width_px=64, camera__height_px=32,
                     camera__cx=31.5, camera__cy=15.5, camera__fx=40.0, camera__fy=40.0)
        depth = render_frame(prepare(s, s.seed), s, 2).depth_m
        assert (depth > 0).mean() > 0.2, p.name


@pytest.mark.slow
def test_a_kitti_sized_canyon_frame_has_plenty_of_corners():
    s = load_scenario(PRESET)
    assert (s.camera.width_px, s.camera.height_px) == (1241, 376)
    setup = prepare(s, s.seed)
    from simgen.render.sequence import final_images

    left, right = final_images(render_frame(setup, s, 120, threads=2), s.seed, 120, RenderOptions())
    for img in (left, right):
        corners = cv2.goodFeaturesToTrack(img, maxCorners=5000, qualityLevel=0.01, minDistance=7)
        assert corners is not None and len(corners) >= 300, len(corners)


def test_isolated_pixels_are_those_unlike_all_four_neighbours():
    from simgen.render.raycast import isolated_pixels

    ids = np.zeros((5, 6), dtype=np.int32)
    ids[2, 3] = 7  # a ray through a crack: unlike all four neighbours
    ids[1, 1] = ids[1, 2] = 4  # a two-pixel sliver: each has a like neighbour
    ids[0, 5] = 9  # the border is not searched
    np.testing.assert_array_equal(isolated_pixels(ids), [2 * 6 + 3])


def test_a_ray_slipping_through_an_edge_is_cast_again_watertight(monkeypatch):
    """Fast embree may miss a ray on a shared edge; the renderer finds the lone pixel and
    recasts it in robust mode, so the image is as if no ray had slipped."""
    cam = rig()
    world_T_cam = pose(np.random.default_rng(9)) @ cam.imu_T_cam
    meshes = [fronto_parallel(15.0, 40.0, world_T_cam)]
    clean = render(meshes, world_T_cam)
    real = Raycaster.mesh_faces

    def leaky(self, origins, directions, robust=False):
        face = real(self, origins, directions, robust)
        if not robust and len(face) == W * H:
            face[37 * W + 81] = -1  # this ray slipped through
        return face

    monkeypatch.setattr(Raycaster, "mesh_faces", leaky)
    repaired = render(meshes, world_T_cam)
    np.testing.assert_array_equal(repaired.depth_m, clean.depth_m)
    np.testing.assert_array_equal(repaired.left, clean.left)


def test_bench_render_prints_the_median_per_pair(small, capsys):
    assert main(["bench-render", str(small), "--pairs", "2", "--repeat", "2", "--threads", "1"]) == 0
    out = capsys.readouterr().out
    assert out.count("s per pair (CPU") == 2
    assert "median" in out and "s per stereo pair incl. writing" in out and "load average" in out


def test_threads_change_nothing_but_speed(small, monkeypatch):
    from simgen.render import frame

    monkeypatch.setattr(frame, "BAND_RAYS", 1000)  # 20 bands of the small image
    s = load_scenario(small)
    setup = prepare(s, 12)
    one, two = render_frame(setup, s, 7, threads=1), render_frame(setup, s, 7, threads=3)
    for a, b in ((one.left, two.left), (one.right, two.right), (one.depth_m, two.depth_m)):
        np.testing.assert_array_equal(a, b)


def test_a_user_mesh_is_rendered_where_it_stands(tmp_path):
    """A scenario without an urban canyon but with a mesh_file wall across the road: the
    rays that reach the wall have exactly the wall's depth, the rest see ground or sky."""
    wall = trimesh.creation.box(extents=(0.2, 10.0, 10.0))
    wall.apply_translation([15.0, 0.0, 0.0])
    wall.export(tmp_path / "wall.stl")
    (tmp_path / "wall.toml").write_text(
        '[trajectory]\nkind = "drive"\nn_frames = 5\nspeed_mps = 1.0\nprofile = [[0.0, 1.0, 0.0]]\n'
        '[landmarks]\ncorridor_density_per_m = 0.0\nmesh_file = "wall.stl"\nsurface_density_per_m2 = 0.0\n'
        f"[camera]\nwidth_px = {W}\nheight_px = {H}\nfx = 71.2\nfy = 71.2\ncx = 79.5\ncy = 59.5\n"
    )
    s = load_scenario(tmp_path / "wall.toml")
    setup = prepare(s, 0)
    k = 3
    depth = render_frame(setup, s, k).depth_m
    T = setup.world_T_cam[k]
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    rays = np.stack([u, v, np.ones((H, W))], -1) @ np.linalg.inv(setup.camera.K).T
    d = rays @ T[:3, :3].T
    x_face = float(np.float32(14.9))  # the wall's face towards the camera (STL stores float32)
    t_wall = (x_face - T[0, 3]) / d[..., 0]
    p = T[:3, 3] + t_wall[..., None] * d
    ground = setup.scene.ground_z_m
    on_wall = (np.abs(p[..., 1]) < 4.99) & (p[..., 2] < 4.99) & (p[..., 2] > ground + 0.01)
    assert on_wall.mean() > 0.05
    np.testing.assert_allclose(depth[on_wall], t_wall[on_wall], rtol=1e-9)
    below = (~on_wall) & (d[..., 2] < 0) & ((ground - T[2, 3]) / d[..., 2] < t_wall)
    assert below.sum() > 100
    np.testing.assert_allclose(depth[below], ((ground - T[2, 3]) / d[..., 2])[below], rtol=1e-9)
    sky = (~on_wall) & (d[..., 2] > 0)
    assert sky.sum() > 100 and np.all(depth[sky] == 0)


@pytest.mark.slow
def test_klt_tracks_follow_the_true_motion_to_a_tenth_of_a_pixel():
    """Corners tracked by pyramidal Lucas-Kanade from frame k to k + 1 of the KITTI-sized
    canyon land where depth and the ground-truth poses send them: the images are consistent
    over time (no flicker) and tile edges move by fractions of a pixel (box-filtered, not
    snapped to pixels). Features on depth edges are left out (not points of one surface)."""
    from scipy.ndimage import maximum_filter, minimum_filter

    from simgen.render.sequence import final_images, renderer

    s = load_scenario(PRESET)
    setup = prepare(s, s.seed)
    K = setup.camera.K
    small_motion, all_errors = [], []
    with renderer(setup, s) as r:
        for k in (50, 120, 250):
            p0, p1 = r.render(setup.world_T_cam[k]), r.render(setup.world_T_cam[k + 1])
            l0 = final_images(p0, s.seed, k, RenderOptions())[0]
            l1 = final_images(p1, s.seed, k + 1, RenderOptions())[0]
            c0 = cv2.goodFeaturesToTrack(l0, 1000, 0.01, 7)
            c1, ok, _ = cv2.calcOpticalFlowPyrLK(l0, l1, c0, None, winSize=(21, 21), maxLevel=3)
            c0, c1, ok = c0[:, 0].astype(float), c1[:, 0].astype(float), ok[:, 0] == 1
            u, v = c0.T
            i, j = np.floor(u).astype(int), np.floor(v).astype(int)
            d = p0.depth_m
            lo, hi = minimum_filter(d, 7)[j, i], maximum_filter(d, 7)[j, i]
            keep = ok & (lo > 0) & (hi < 1.05 * lo)
            fu, fv = u - i, v - j  # inverse depth is affine in (u, v) on a plane: interpolate it
            inv = 1.0 / np.where(d > 0, d, np.inf)
            with np.errstate(divide="ignore"):  # sky pixels: infinite depth, left out by keep
                z = 1.0 / (
                    inv[j, i] * (1 - fu) * (1 - fv) + inv[j, i + 1] * fu * (1 - fv)
                    + inv[j + 1, i] * (1 - fu) * fv + inv[j + 1, i + 1] * fu * fv
                )
            u, v, z = u[keep], v[keep], z[keep]
            X = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z, np.ones_like(z)], 1)
            Y = X @ (se3.inverse(setup.world_T_cam[k + 1]) @ setup.world_T_cam[k]).T
            pred = (Y[:, :3] / Y[:, 2:3]) @ K.T
            err = np.linalg.norm(pred[:, :2] - c1[keep], axis=1)
            motion = np.linalg.norm(pred[:, :2] - c0[keep], axis=1)
            small_motion.append(err[motion < 10])
            all_errors.append(err)
    small, every = np.concatenate(small_motion), np.concatenate(all_errors)
    assert small.size > 200 and every.size > 1500
    assert np.median(small) < 0.15, np.median(small)
    assert np.median(every) < 0.5, np.median(every)
