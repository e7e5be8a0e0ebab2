"""The generator's options closer to real captures: weakly textured materials,
dark backgrounds, object-centred rings with upside-down views, camera effects."""
from __future__ import annotations

import numpy as np
import pytest

from pvamvs.runtime.mvsnet_format import read_mvsnet_scene
from pvamvs.synthetic import render_scene
from pvamvs.synthetic.__main__ import main as synth_main
from pvamvs.synthetic.composition import MIXES, compose_scene
from pvamvs.synthetic.render import ViewLook, develop, random_look
from pvamvs.synthetic.rigs import make_rig
from pvamvs.synthetic.textures import MATERIALS, cloth_texture, make_texture, plain_texture, streaked_cloth_texture

SIZE = (64, 48)


def test_plain_materials_are_weakly_textured_and_plaster_is_light():
    rng = np.random.default_rng(0)
    textured = make_texture(rng, "noise", 64)
    for material in MATERIALS:
        tex, spec, shin = plain_texture(rng, material, 64)
        lum = tex.mean(axis=2)
        # a few percent of contrast, against tens of percent for the textured kinds
        assert lum.std() / lum.mean() < 0.08 < textured.mean(axis=2).std() / textured.mean(axis=2).mean()
        assert 0 <= spec <= 0.25 and shin > 1
    tex, _, _ = plain_texture(np.random.default_rng(1), "plaster", 64)
    assert tex.mean() > 0.6
    with pytest.raises(ValueError, match="unknown material"):
        plain_texture(rng, "velvet")


def test_plaster_mix_clusters_plain_objects_and_darkens_some_backgrounds():
    dark, plain_share, spreads = 0, [], []
    for seed in range(12):
        rig = make_rig("ring", np.random.default_rng([seed, 2]), 6, SIZE)
        content = compose_scene(np.random.default_rng(seed), rig, MIXES["plaster"])
        ground, room = (content.textures[p.texture].image for p in content.primitives[:2])
        dark += bool(ground.mean() < 0.2 and room.mean() < 0.2)
        objs = content.primitives[2:]
        contrast = [content.textures[o.texture].image.mean(axis=2).std() for o in objs]
        plain_share.append(np.mean([c < 0.05 for c in contrast]))
        spreads.append(max(np.linalg.norm(o.center[:2]) for o in objs) / rig.region_radius)
    assert 3 <= dark <= 11  # dark_prob 0.6 of 12 scenes
    assert 0.5 < np.mean(plain_share) <= 1.0
    assert max(spreads) < 0.5  # centred: within 0.45 region radii


def test_ring_rig_has_rings_at_distinct_elevations_and_upside_down_views():
    flipped_any, spans = False, []
    for seed in range(10):
        rig = make_rig("ring", np.random.default_rng(seed), 10, SIZE)
        assert rig.kind == "ring" and len(rig.cameras) == 10
        centers = np.stack([c.center for c in rig.cameras])
        el = np.degrees(np.arcsin((centers[:, 2] - 0.25) / np.linalg.norm(centers - [0, 0, 0.25], axis=1)))
        spans.append(np.ptp(el))
        for cam in rig.cameras:
            # every camera looks at the object: the region's centre projects near the image centre
            p = cam.K @ (cam.R @ np.array([0.0, 0.0, 0.25]) + cam.t)
            assert p[2] > 0 and abs(p[0] / p[2] - SIZE[0] / 2) < 0.35 * SIZE[0]
            # camera y (image down) against world up: > 0 means the camera is upside down
            flipped_any |= bool(cam.R[1] @ np.array([0.0, 0.0, 1.0]) > 0.5)
    assert flipped_any and max(spans) > 25


def test_real_camera_adds_jpeg_and_leaves_default_looks_as_they_were():
    a = random_look(np.random.default_rng(5))
    b = random_look(np.random.default_rng(5), camera="default")
    assert a == b and a.jpeg_quality == 0
    reals = [random_look(np.random.default_rng(i), camera="real") for i in range(20)]
    assert sum(lk.jpeg_quality > 0 for lk in reals) >= 10
    assert all(55 <= lk.jpeg_quality <= 95 for lk in reals if lk.jpeg_quality)
    with pytest.raises(ValueError, match="unknown camera"):
        random_look(np.random.default_rng(0), camera="phone")
    # JPEG at quality 60 changes a smooth gradient with noise, but only a little
    rad = np.tile(np.linspace(0.1, 0.9, 64, dtype=np.float32)[None, :, None], (48, 1, 3))
    plain = develop(rad, ViewLook(), np.random.default_rng(0))
    jpeg = develop(rad, ViewLook(jpeg_quality=60), np.random.default_rng(0))
    diff = np.abs(plain.astype(int) - jpeg.astype(int))
    assert jpeg.shape == plain.shape and jpeg.dtype == np.uint8 and 0 < diff.mean() < 4


def test_default_options_render_the_same_scene():
    a = render_scene(3, n_views=3, size=SIZE, ss=1)
    b = render_scene(3, n_views=3, size=SIZE, ss=1, camera="default")
    c = render_scene(3, n_views=3, size=SIZE, ss=1, camera="real")
    assert all(np.array_equal(x[0], y[0]) for x, y in zip(a.images, b.images))
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a.images, c.images))
    assert all(np.array_equal(x, y) for x, y in zip(a.depths, c.depths))  # geometry is the camera's business only


def test_command_line_ring_plaster_real_scene_is_readable(tmp_path):
    out = tmp_path / "s"
    assert synth_main(["scene", str(out), "--seed", "400", "--views", "4", "--size", "64x48",
                       "--rig", "ring", "--mix", "plaster", "--camera", "real"]) == 0
    scene = read_mvsnet_scene(out)
    assert sorted(scene.views) == [0, 1, 2, 3]
    assert all(v.camera.depth_min > 0 for v in scene.views.values())


def test_studio_void_has_no_depth_and_ranges_span_the_objects():
    """A void background hides what is behind it, renders near black and has no ground
    truth, so each view's depth range is the objects' alone."""
    voids = 0
    for seed in range(6):
        scene = render_scene(seed, 4, SIZE, "ring", "studio", 48, camera="real")
        if not scene.content.void:
            assert all((d > 0).all() for d in scene.depths)  # the dark room: depth everywhere
            continue
        voids += 1
        assert scene.params()["void"] is True
        for cam, depth, (img,) in zip(scene.cameras, scene.depths, scene.images):
            empty = depth == 0
            assert 0.05 < empty.mean() < 0.98
            assert img[empty].mean() < 10 and img[empty].mean() < 0.5 * img[~empty].mean()
            assert cam.depth_min <= depth[~empty].min() and depth.max() <= cam.depth_max
    assert voids >= 2  # 70% of the scenes
    # the older mixes draw no void and keep their scenes
    assert not render_scene(0, 2, SIZE, "ring", "plaster", 48).content.void


def test_backdrop_void_is_a_dark_grey_cloth_without_depth():
    """The backdrop mix's void has no depth either, but is a lit cloth: darker than
    the objects, brighter than the studio's black, and with texture to match."""
    greys, spreads = [], []
    for seed in range(8):
        scene = render_scene(seed, 3, SIZE, "ring", "backdrop", 48, camera="real")
        if not scene.content.void:
            continue
        for depth, (img,) in zip(scene.depths, scene.images):
            empty = depth == 0
            assert 0.05 < empty.mean() < 0.98
            grey = img.mean(axis=-1)
            assert np.median(grey[empty]) < np.median(grey[~empty])
            greys.append(np.median(grey[empty]))
            spreads.append(np.percentile(grey[empty], 90) - np.percentile(grey[empty], 10))
    assert len(greys) >= 6  # 85% of the scenes
    assert 8 < np.median(greys) < 60 and np.median(spreads) > 5


def test_backdrop_streaked_is_the_backdrop_with_a_streaked_cloth():
    """The backdrop mix's rigs; the void (still without depth) is a cloth whose
    gradients favour one direction (the pile's streaks, structure tensor), which the
    plain backdrop cloth's do not."""
    voids = 0
    for seed in range(6):
        dim = render_scene(seed, 2, SIZE, "ring", "backdrop", 48, camera="real")
        streaked = render_scene(seed, 2, SIZE, "ring", "backdrop_streaked", 48, camera="real")
        assert [c.extrinsic.tolist() for c in dim.cameras] == [c.extrinsic.tolist() for c in streaked.cameras]
        if streaked.content.void:
            voids += 1
            assert all(0.05 < (depth == 0).mean() < 0.98 for depth in streaked.depths)
    assert voids >= 3

    def anisotropy(texture):
        gy, gx = np.gradient(texture.mean(axis=-1))
        lo, hi = np.linalg.eigvalsh([[np.mean(gx * gx), np.mean(gx * gy)], [np.mean(gx * gy), np.mean(gy * gy)]])
        return hi / lo

    for seed in range(4):
        assert anisotropy(streaked_cloth_texture(np.random.default_rng(seed))) > 1.5
        assert anisotropy(cloth_texture(np.random.default_rng(seed))) < 1.2
