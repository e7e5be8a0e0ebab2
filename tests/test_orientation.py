"""runtime.orientation: views turned upright in exact quarter turns, maps turned back
onto the original grid; pva-infer's --orient on real small scenes."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from support import run_cmd

from pvamvs.core.camera import Camera
from pvamvs.core.mvsnet_files import format_cam, read_cam_file
from pvamvs.core.pfm import read_pfm
from pvamvs.runtime.orientation import quarter_turns, scene_up, turn_view, unturn_map


def look_at(centre, target, up=(0.0, 0.0, 1.0), roll_deg=0.0) -> Camera:
    """A camera at ``centre`` looking at ``target``, image y along -``up``, rolled about its axis."""
    z = np.asarray(target, float) - centre
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(up, float), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.radians(roll_deg)
    x, y = np.cos(r) * x + np.sin(r) * y, -np.sin(r) * x + np.cos(r) * y
    E = np.eye(4)
    E[:3, :3] = np.stack([x, y, z])
    E[:3, 3] = -E[:3, :3] @ centre
    return Camera(np.array([[70.0, 0.0, 30.5], [0.0, 72.0, 17.25], [0.0, 0.0, 1.0]]), E, size=(64, 32))


def ring(n=8, height=0.4, rolls=(0.0,), arc=360.0) -> list[Camera]:
    angles = np.radians(np.linspace(0, arc, n, endpoint=arc < 360))
    return [look_at(np.array([np.cos(a), np.sin(a), height]), [0, 0, 0], roll_deg=rolls[i % len(rolls)]) for i, a in enumerate(angles)]


@pytest.mark.parametrize("k", [1, 2, 3])
def test_a_turned_view_shows_each_pixel_where_its_camera_projects_it(k):
    rng = np.random.default_rng(k)
    cam = ring(5)[2]
    img = rng.random((32, 64, 3)).astype(np.float32)
    timg, tcam = turn_view(img, cam, k, 4)
    assert timg.shape == ((64, 32, 3) if k % 2 else (32, 64, 3)) and tcam.size == (timg.shape[1], timg.shape[0])
    ys, xs = np.mgrid[3:29, 3:61]
    d = rng.uniform(0.5, 2.0, xs.size)
    rays = np.linalg.inv(cam.K) @ np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    world = cam.R.T @ (rays * d - cam.t[:, None])
    p = tcam.K @ (tcam.R @ world + tcam.t[:, None])
    assert np.allclose(p[2], d)  # depth along the ray is unchanged
    u, v = p[0] / p[2], p[1] / p[2]
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    assert np.allclose(u, ui, atol=1e-6) and np.allclose(v, vi, atol=1e-6)
    assert np.array_equal(timg[vi, ui], img[ys.ravel(), xs.ravel()])


@pytest.mark.parametrize("k", [1, 2, 3])
def test_maps_turned_back_land_exactly_on_the_original_map_grid(k):
    h, w, stride = 32, 64, 4
    index = np.arange(h * w, dtype=np.float32).reshape(h, w)
    turned, _ = turn_view(index, ring(3)[0], k, stride)
    # a network's map of the turned view holds turned-image pixels (stride*i, stride*j)
    assert np.array_equal(unturn_map(turned[::stride, ::stride], k), index[::stride, ::stride])


def test_upright_rings_arcs_and_cameras_looking_up_need_no_turn():
    for cams in (ring(8), ring(5, arc=60.0), ring(6, height=-0.5), ring(8, rolls=(0.0, 180.0))):
        up = scene_up(cams)
        assert up is not None and up @ [0, 0, 1] > 0.9  # an arc's image y axes also lean towards its centre
        turns = [quarter_turns(c, up) for c in cams]
        assert all(t in (0, 2) for t in turns) and turns[0] == 0
    assert [quarter_turns(c, scene_up(ring(8, rolls=(0.0, 180.0)))) for c in ring(8, rolls=(0.0, 180.0))] == [0, 2] * 4


def test_cameras_rolled_sideways_are_turned_upright():
    for cams in (ring(8, rolls=(90.0,)), ring(8, rolls=(90.0, -90.0)), ring(5, arc=60.0, rolls=(-90.0,))):
        up = scene_up(cams)
        assert up is not None and up @ [0, 0, 1] > 0.9
        for c in cams:
            k = quarter_turns(c, up)
            _, t = turn_view(np.zeros((32, 64)), c, k, 4)
            assert -t.R[1] @ [0, 0, 1] > 0.9  # image up is the scene's up
            assert quarter_turns(c, up, parity=1 - k % 2) % 2 != k % 2


def test_cameras_that_agree_on_nothing_are_left_as_they_are():
    rng = np.random.default_rng(0)
    cams = [look_at(rng.normal(size=3) * 2, [0, 0, 0], up=rng.normal(size=3)) for _ in range(12)]
    assert scene_up(cams) is None
    assert quarter_turns(cams[0], None) == 0


def _rolled_copy(src, dst):
    """The scene with every view turned a quarter clockwise (its cameras exact)."""
    (dst / "images").mkdir(parents=True)
    (dst / "cams").mkdir()
    (dst / "pair.txt").write_text((src / "pair.txt").read_text())
    for img_path in sorted((src / "images").iterdir()):
        v = int(img_path.stem)
        img = cv2.imread(str(img_path))
        cam = read_cam_file(src / "cams" / f"{v:08d}_cam.txt")
        timg, tcam = turn_view(img, cam.with_size((img.shape[1], img.shape[0])), 3, 1)
        cv2.imwrite(str(dst / "images" / img_path.name), timg)
        text = format_cam(tcam).rstrip("\n") + f"\n{cam.depth_min} {cam.depth_interval} {cam.depth_num}\n"
        (dst / "cams" / f"{v:08d}_cam.txt").write_text(text)


def test_pva_infer_turns_a_rolled_ring_and_writes_maps_in_each_views_own_frame(tmp_path):
    """A ring of views rolled sideways: --orient auto runs them upright, writes
    each view's maps on its own grid with its own camera, and records the turns;
    an upright scene runs byte for byte as with --orient none."""
    from pvamvs.synthetic import generate_scene

    up_dir = tmp_path / "upright"
    generate_scene(str(up_dir), seed=100105, n_views=5, size=(128, 96), rig="arc", depth_num=48)
    rolled = tmp_path / "rolled"
    _rolled_copy(up_dir, rolled)
    flags = ["--levels", "1", "--no-fusion", "--no-report", "--no-preview", "--threads", "2"]
    runs = {}
    for name, scene, orient in (("up_auto", up_dir, "auto"), ("up_none", up_dir, "none"), ("roll_auto", rolled, "auto"), ("roll_none", rolled, "none")):
        out = tmp_path / name
        proc = run_cmd("pva-infer", str(scene), "-o", str(out), "--orient", orient, *flags)
        runs[name] = (out, json.loads((out / "summary.json").read_text()), proc.stderr)
    # upright: nothing turned, the same bytes
    assert all(v["turns"] == 0 for v in runs["up_auto"][1]["views"]) and "turned upright" not in runs["up_auto"][2]
    for v in range(5):
        a = (runs["up_auto"][0] / "depth_est" / f"{v:08d}.pfm").read_bytes()
        assert a == (runs["up_none"][0] / "depth_est" / f"{v:08d}.pfm").read_bytes()
    # rolled: turned back upright, maps in the rolled views' own frame and camera
    out, summary, err = runs["roll_auto"]
    assert [v["turns"] for v in summary["views"]] == [1] * 5 and "5 of 5 views turned upright" in err
    assert all(v["turns"] == 0 for v in runs["roll_none"][1]["views"])
    for v in range(5):
        d = read_pfm(out / "depth_est" / f"{v:08d}.pfm")
        assert d.shape == (128 // 4, 96 // 4)
        cam = read_cam_file(out / "cams" / f"{v:08d}_cam.txt")
        scene_cam = read_cam_file(rolled / "cams" / f"{v:08d}_cam.txt").scaled(0.25)
        assert np.allclose(cam.K, scene_cam.K) and np.allclose(cam.extrinsic, scene_cam.extrinsic)


def _upright_after_turning(cams, up):
    """Every view's image up as near the scene's up as its tilt allows."""
    for c in cams:
        _, t = turn_view(np.zeros((32, 64)), c, quarter_turns(c, up), 4)
        best = np.hypot(*(c.R[:2] @ [0, 0, 1]))  # the cosine of the view's tilt
        if -t.R[1] @ [0, 0, 1] < 0.99 * best:
            return False
    return True


@pytest.mark.parametrize("elevation", [45, 60, 75])
def test_rings_looking_steeply_down_are_turned_upright_whatever_their_roll(elevation):
    h = np.tan(np.radians(elevation))
    for rolls in ((0.0,), (90.0,), (0.0, 90.0, 180.0, -90.0), (180.0, 0.0, 0.0)):
        cams = ring(12, height=h, rolls=rolls)
        up = scene_up(cams)
        assert up is not None and up @ [0, 0, 1] > 0.99, (elevation, rolls)
        assert _upright_after_turning(cams, up)
    # a half ring too: the centres still spread over their plane
    cams = ring(7, height=h, rolls=(0.0, 90.0), arc=180.0)
    assert scene_up(cams) @ [0, 0, 1] > 0.99 and _upright_after_turning(cams, scene_up(cams))


def test_views_rolled_every_way_along_a_line_or_looking_across_their_plane_are_left_as_they_are():
    rolls = (0.0, 90.0, 180.0, -90.0)
    line = [look_at(np.array([x, -2.0, 0.5]), [x, 0, 0], roll_deg=rolls[i % 4]) for i, x in enumerate(np.linspace(-2, 2, 8))]
    assert scene_up(line) is None  # no plane: up could be any normal of the line
    level = [look_at(np.array([np.cos(a), np.sin(a), 0.0]), [0, 0, 0], roll_deg=rolls[i % 4]) for i, a in enumerate(np.linspace(0, 6, 8))]
    assert scene_up(level) is None  # the plane's normal is known, its sign is not


@pytest.mark.parametrize("roll, turned", [(50.0, False), (-55.0, False), (70.0, True), (-80.0, True), (150.0, True)])
def test_a_view_is_turned_only_when_up_is_more_than_60_degrees_from_its_image_up(roll, turned):
    cam = look_at(np.array([1.0, 0.0, 0.0]), [0, 0, 0], roll_deg=roll)
    k = quarter_turns(cam, np.array([0.0, 0.0, 1.0]))
    assert (k != 0) == turned
    _, t = turn_view(np.zeros((32, 64)), cam, k, 4)
    assert -t.R[1] @ [0, 0, 1] >= np.cos(np.radians(60)) - 1e-9
