"""The synthetic scene generator: exact depth, determinism, layouts, pairs, ground truth."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pvamvs.core.camera import Camera
from pvamvs.core.pfm import read_pfm
from pvamvs.core.view_score import mvsnet_angle_score as angle_weight
from pvamvs.runtime.mvsnet_format import read_mvsnet_scene
from pvamvs.synthetic import generate_dtu_layout, generate_scene, generate_scenes, gt_points, render_scene, scene_gt_points
from pvamvs.synthetic.__main__ import main as synth_main
from pvamvs.synthetic.composition import SceneContent
from pvamvs.synthetic.pairs import sample_points
from pvamvs.synthetic.primitives import Box, Cylinder, Ellipsoid, Ground, Room, rotation_zyx
from pvamvs.synthetic.render import random_look, render_view
from pvamvs.synthetic.rigs import look_at
from pvamvs.synthetic.textures import KINDS, Texture, make_texture

SMALL = (64, 48)


@pytest.fixture(scope="module")
def small_scene():
    return render_scene(7, n_views=4, size=SMALL, rig="arc", ss=1)


def _ray(o, d):
    return np.asarray(o, float), np.asarray([d], float)


# ------------------------------------------------------------- primitives


def test_sphere_box_cylinder_hits_are_analytic():
    o, d = _ray([0, 0, 5.0], [0, 0, -1.0])
    assert Ellipsoid(center=[0, 0, 0], size=[1, 1, 1]).intersect(o, d)[0] == pytest.approx(4.0, abs=1e-12)
    assert Ellipsoid(center=[0, 0, 0], size=[2, 2, 0.5]).intersect(o, d)[0] == pytest.approx(4.5, abs=1e-12)
    assert Box(center=[0, 0, 0], size=[1, 1, 1]).intersect(o, d)[0] == pytest.approx(4.0, abs=1e-12)
    # A box turned 45 degrees about x: the ray meets its edge at z = sqrt(2).
    box = Box(center=[0, 0, 0], size=[1, 1, 1], rotation=rotation_zyx(0, 0, np.pi / 4))
    assert box.intersect(o, d)[0] == pytest.approx(5 - np.sqrt(2), abs=1e-12)
    cyl = Cylinder(center=[0, 0, 0], size=[0.5, 0.5, 2.0])
    assert cyl.intersect(o, d)[0] == pytest.approx(3.0, abs=1e-12)  # the top cap
    side = cyl.intersect(np.array([5.0, 0, 0]), np.array([[-1.0, 0, 0]]))[0]
    assert side == pytest.approx(4.5, abs=1e-12)
    assert np.isinf(cyl.intersect(np.array([5.0, 0, 3.0]), np.array([[-1.0, 0, 0]]))[0])  # above it


def test_ground_and_room_are_hit_from_inside():
    o = np.array([0.0, 0.0, 2.0])
    d = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    g = Ground(center=np.zeros(3), size=np.ones(3)).intersect(o, d)
    assert g[0] == pytest.approx(2.0) and np.isinf(g[1]) and np.isinf(g[2])
    room = Room(center=[0, 0, 2.0], size=[3.0, 3.0, 2.0]).intersect(o, d)
    np.testing.assert_allclose(room, [2.0, 3.0, 2.0])


def test_normals_point_outwards():
    s = Ellipsoid(center=[1, 2, 3], size=[1, 1, 1])
    p = np.array([[1.0, 0, 0], [0, 0, -1.0]])
    np.testing.assert_allclose(s.normal_local(p), p)
    b = Box(center=[0, 0, 0], size=[1, 2, 3])
    np.testing.assert_allclose(b.normal_local(np.array([[0.2, 2.0, 0.1]])), [[0, 1, 0]])
    c = Cylinder(center=[0, 0, 0], size=[1, 1, 2])
    np.testing.assert_allclose(c.normal_local(np.array([[0.0, 1.0, 0.5], [0.2, 0.1, 2.0]])), [[0, 1, 0], [0, 0, 1]])


def test_depth_map_of_a_sphere_is_exact():
    """Rendered depth equals the closed-form ray-sphere distance times the ray's z-scale."""
    size = (40, 30)
    K = np.array([[50.0, 0, 20], [0, 50.0, 15], [0, 0, 1]])
    cam = Camera(K, look_at(np.array([0.0, -4.0, 1.0]), np.array([0.0, 0.0, 1.0])))
    sphere = Ellipsoid(center=[0, 0, 1.0], size=[1, 1, 1], texture=0)
    content = SceneContent([Ground(center=np.zeros(3), size=np.ones(3), texture=0), Room(center=[0, 0, 5], size=[10, 10, 5], texture=0), sphere],
                           [Texture(make_texture(np.random.default_rng(0), "noise", 32), 8.0)], np.array([0, 0, 1.0]), 1)
    depth, imgs = render_view(content, cam, size, [random_look(np.random.default_rng(0))], np.random.default_rng(0), ss=1)
    assert depth[15, 20] == pytest.approx(3.0, abs=1e-6)  # the centre ray meets the sphere at distance 3
    ys, xs = np.mgrid[0:30, 0:40]
    rays = np.stack([(xs - 20) / 50.0, (ys - 15) / 50.0, np.ones_like(xs, float)], -1)  # camera frame, z = 1
    # |t * ray - (0, 0, 4)|^2 = 1 in the camera frame.
    a = (rays**2).sum(-1)
    b = -2 * 4.0 * rays[..., 2]
    disc = b * b - 4 * a * 15.0
    on = disc > 1e-3
    t = (-b[on] - np.sqrt(disc[on])) / (2 * a[on])
    np.testing.assert_allclose(depth[on], t, rtol=2e-6)
    assert on.sum() > 100 and imgs[0].shape == (30, 40, 3) and imgs[0].dtype == np.uint8


# ------------------------------------------------------------- scenes


def test_same_seed_same_scene_other_seed_other_scene(small_scene):
    again = render_scene(7, n_views=4, size=SMALL, rig="arc", ss=1)
    other = render_scene(8, n_views=4, size=SMALL, rig="arc", ss=1)
    for a, b in zip(small_scene.images, again.images):
        np.testing.assert_array_equal(a[0], b[0])
    for a, b in zip(small_scene.depths, again.depths):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(small_scene.images[0][0], other.images[0][0])


def test_every_pixel_has_depth_inside_the_cam_range(small_scene):
    for cam, d in zip(small_scene.cameras, small_scene.depths):
        assert (d > 0).all()  # the room closes the scene
        assert cam.depth_min < d.min() and d.max() < cam.depth_max
        assert cam.depth_num == 48
        assert cam.depth_interval == pytest.approx((cam.depth_max - cam.depth_min) / 48)


def test_depths_agree_between_views(small_scene):
    """A surface point seen by view 0 lands where view 1 sees the same depth (where not occluded)."""
    c0, c1 = small_scene.cameras[0], small_scene.cameras[1]
    pts = sample_points(c0, small_scene.depths[0], 1)
    xc = pts @ c1.R.T + c1.t
    uv = xc @ c1.K.T
    u, v = uv[:, 0] / uv[:, 2], uv[:, 1] / uv[:, 2]
    # Points that project (almost) exactly onto a pixel of view 1, inside it.
    ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
    near = (np.abs(u - ui) < 0.05) & (np.abs(v - vi) < 0.05) & (ui >= 0) & (ui < SMALL[0]) & (vi >= 0) & (vi < SMALL[1])
    d1 = small_scene.depths[1][vi[near], ui[near]]
    rel = np.abs(d1 - xc[near, 2]) / xc[near, 2]
    assert near.sum() > 20
    # Most agree closely (the rest are occluded in view 1 or sit on a depth edge).
    assert np.median(rel) < 2e-3 and (rel < 0.01).mean() > 0.7


def test_views_differ_in_lighting_unless_asked_not_to():
    looks = [random_look(np.random.default_rng(i)) for i in range(4)]
    assert len({round(lk.exposure, 6) for lk in looks}) == 4
    same = [random_look(np.random.default_rng(i), heterogeneity=0.0, noise=False) for i in range(4)]
    assert len({(lk.exposure, lk.light_gain, lk.ambient, lk.gamma) for lk in same}) == 1
    assert all(lk.read_noise == 0 and lk.blur_sigma == 0 for lk in same)


def test_textures_tile_and_vary():
    rng = np.random.default_rng(3)
    stds = []
    for kind in KINDS:
        tex = Texture(make_texture(rng, kind, 64), scale=16.0)
        u = np.linspace(0, 3, 50)
        np.testing.assert_allclose(tex.sample(u, u * 0.5, 1.0), tex.sample(u + 4.0, u * 0.5 + 4.0, 1.0), atol=2e-3)  # period 64/16 = 4
        stds.append(float(tex.image.std()))
    assert min(stds) > 0.01 and len({round(s, 3) for s in stds}) == len(KINDS)


def test_walk_rig_moves_the_camera_along_a_path():
    s = render_scene(11, n_views=5, size=(48, 32), rig="walk", ss=1)
    centers = np.stack([c.center for c in s.cameras])
    steps = np.linalg.norm(np.diff(centers, axis=0), axis=1)
    assert (steps > 0.05).all() and (steps < 0.25).all()
    assert s.rig == "walk" and np.ptp(centers[:, 2]) < 0.1  # roughly constant height


def test_pair_scores_prefer_nearby_views(small_scene):
    assert angle_weight(np.array([5.0]))[0] == pytest.approx(1.0)
    assert angle_weight(np.array([15.0]))[0] > angle_weight(np.array([40.0]))[0] > 0
    centers = np.stack([c.center for c in small_scene.cameras])
    for ref, srcs in small_scene.pairs.items():
        assert [s for s, _ in srcs] and ref not in [s for s, _ in srcs]
        scores = [sc for _, sc in srcs]
        assert scores == sorted(scores, reverse=True)
        dist = np.linalg.norm(centers - centers[ref], axis=1)
        dist[ref] = np.inf
        # The best source is one of the two closest cameras.
        assert srcs[0][0] in np.argsort(dist)[:2]


# ------------------------------------------------------------- on disk


def test_generate_scene_writes_a_scene_the_runtime_reads(tmp_path):
    out = tmp_path / "scene"
    s = generate_scene(out, seed=5, n_views=3, size=SMALL, depth_num=32, ss=1)
    scene = read_mvsnet_scene(out)
    assert sorted(scene.views) == [0, 1, 2]
    for vid, view in scene.views.items():
        cam = view.camera
        np.testing.assert_allclose(cam.K, s.cameras[vid].K)
        np.testing.assert_allclose(cam.extrinsic, s.cameras[vid].extrinsic)
        assert cam.depth_num == 32 and cam.depth_max == pytest.approx(s.cameras[vid].depth_max)
        np.testing.assert_array_equal(read_pfm(out / "depths" / f"{vid:08d}.pfm"), s.depths[vid])
    assert scene.pairs[0] == [j for j, _ in s.pairs[0]]
    assert json.loads((out / "scene.json").read_text())["seed"] == 5
    with pytest.raises(Exception, match="not empty"):
        generate_scene(out, seed=5, n_views=3, size=SMALL)


def test_gt_points_lie_on_the_depth_maps(tmp_path, small_scene):
    pts = gt_points(small_scene.cameras, small_scene.depths, step=4)
    assert pts.shape == (4 * (SMALL[1] // 4) * (SMALL[0] // 4), 3)
    cam = small_scene.cameras[0]
    first = pts[: (SMALL[1] // 4) * (SMALL[0] // 4)]
    z = (first @ cam.R.T + cam.t)[:, 2]
    np.testing.assert_allclose(z, small_scene.depths[0][::4, ::4].ravel(), rtol=1e-9)
    generate_scene(tmp_path / "s", seed=7, n_views=4, size=SMALL, ss=1)
    np.testing.assert_allclose(scene_gt_points(tmp_path / "s", step=4), pts, rtol=1e-6)


def test_a_later_call_adds_to_the_split_list(tmp_path):
    small = dict(n_views=3, size=(64, 48), depth_num=8, ss=1)
    assert generate_scenes(tmp_path, [3, 1], **small) == ["scene_000003", "scene_000001"]
    # other seeds, then one already there: the list grows, in order, without repeats
    assert generate_scenes(tmp_path, [2, 3], **small) == ["scene_000003", "scene_000001", "scene_000002"]
    assert (tmp_path / "train.txt").read_text().split() == ["scene_000003", "scene_000001", "scene_000002"]
    # a listed scene that is no longer complete drops out; another split has its own list
    (tmp_path / "scene_000001" / "scene.json").unlink()
    assert generate_scenes(tmp_path, [2], split="val", **small) == ["scene_000002"]
    assert generate_scenes(tmp_path, [2], **small) == ["scene_000003", "scene_000002"]


def test_dtu_layout_shares_one_rig(tmp_path):
    root = tmp_path / "dtu"
    scenes = generate_dtu_layout(root, seeds=[1, 2], n_views=3, size=(64, 32), n_lights=2, ss=1)
    assert (root / "lists" / "train.txt").read_text().split() == ["scan1", "scan2"]
    for s in scenes:
        for v in range(3):
            for light in range(2):
                assert (root / "Rectified" / f"scan{s.seed}_train" / f"rect_{v + 1:03d}_{light}_r5000.png").is_file()
            d = read_pfm(root / "Depths" / f"scan{s.seed}_train" / f"depth_map_{v:04d}.pfm")
            np.testing.assert_array_equal(d, s.depths[v][::4, ::4])
    np.testing.assert_array_equal(scenes[0].cameras[1].extrinsic, scenes[1].cameras[1].extrinsic)
    assert not np.array_equal(scenes[0].images[0][0], scenes[0].images[0][1])  # two lightings differ
    assert not np.array_equal(scenes[0].depths[0], scenes[1].depths[0])  # two scans differ


def test_command_line_errors_are_one_line(tmp_path, capsys):
    (tmp_path / "x").mkdir()
    assert synth_main(["gt-cloud", str(tmp_path / "x"), "-o", str(tmp_path / "gt.ply")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("pva-synth: error: ") and "pair.txt" in err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "f").write_text("")
    assert synth_main(["scene", str(tmp_path / "full"), "--seed", "1", "--views", "2", "--size", "32x32"]) == 2
    assert "not empty" in capsys.readouterr().err


def test_generator_never_imports_torch(tmp_path):
    code = (
        "import sys; from pvamvs.synthetic import generate_scene; "
        f"generate_scene({str(tmp_path / 's')!r}, 1, n_views=2, size=(32, 32), ss=1); "
        "assert 'torch' not in sys.modules, 'torch was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
