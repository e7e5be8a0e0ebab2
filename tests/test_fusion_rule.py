"""The filtering + fusion rule on analytic scenes (tests/fusion_scenes.py): the vectorised
implementation against the straightforward one, the geometric test's thresholds,
non-finite depths, options, colours."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
from fusion_scenes import make_scene, perturb
from naive_fusion import naive_fuse

from pvamvs.core.camera import Camera
from pvamvs.fusion import geometry
from pvamvs.fusion.colors import sample_colors
from pvamvs.fusion.filter_fuse import FusionOptions, fuse_depth_maps, map_camera
from pvamvs.fusion.geometry import backproject, check_consistency, prepare_depth
from pvamvs.fusion.voxel import voxel_downsample


@pytest.fixture(scope="module")
def noisy():
    scene = make_scene(9, 80, 60, 5, spread_deg=12)
    rng = np.random.default_rng(3)
    depths = {v: perturb(d, 0.002, 0.05, rng) for v, d in scene.depths.items()}
    confs = {v: rng.uniform(0.6, 1.0, d.shape).astype(np.float32) for v, d in depths.items()}
    return scene, depths, confs


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"conf": 0.7, "min_views": 2},
        {"reproj": 0.5, "rel_depth": 0.003, "max_sources": 3},
        {"min_views": 5, "conf": 0.0},
    ],
)
def test_same_cloud_as_the_straightforward_implementation(noisy, kw):
    scene, depths, confs = noisy
    opt = FusionOptions(keep_masks=True, **kw)
    pts, rgb, stats = fuse_depth_maps(scene.cameras, depths, confs, None, scene.pairs, opt)
    ref_pts, finals = naive_fuse(scene.cameras, depths, confs, scene.pairs, **{**{"conf": 0.9}, **kw})
    assert len(pts) > 1000
    assert pts.dtype == np.float32 and rgb.dtype == np.uint8 and rgb.shape == pts.shape
    # Bit for bit: the same float32 rounding, sums in the same order.
    assert np.array_equal(pts, ref_pts)
    for s in stats:
        assert np.array_equal(s.masks["final"], finals[s.view])
        assert s.points == int(finals[s.view].sum())


def test_threads_give_the_same_cloud(noisy):
    scene, depths, confs = noisy
    images = {v: np.full((60, 80, 3), v, np.uint8) for v in depths}
    one = fuse_depth_maps(scene.cameras, depths, confs, images, scene.pairs, FusionOptions(workers=1))
    three = fuse_depth_maps(scene.cameras, depths, confs, images, scene.pairs, FusionOptions(workers=3))
    assert np.array_equal(one[0], three[0]) and np.array_equal(one[1], three[1])
    assert [s.as_dict() for s in one[2]] == [s.as_dict() for s in three[2]]


def test_exact_depths_fuse_onto_the_surface():
    scene = make_scene(9, 80, 60, 5, spread_deg=8)
    ones = {v: np.ones_like(d) for v, d in scene.depths.items()}
    pts, _, stats = fuse_depth_maps(scene.cameras, scene.depths, ones, None, scene.pairs)
    dist = scene.distance(pts)
    # ~3/4 of all pixels survive; the rest are silhouettes, occlusions, image borders.
    assert 0.7 < len(pts) / sum(s.pixels for s in stats) < 0.85
    # Bilinear samples of a curved depth map: sub-0.1-unit errors at depth ~600, the
    # tail at grazing silhouettes (the 1% relative test lets up to ~6 units through).
    assert np.median(dist) < 0.01 and np.percentile(dist, 99) < 0.6 and dist.max() < 3


def test_relative_depth_threshold():
    scene = make_scene(9, 80, 60, 5, spread_deg=8)
    ref = 4
    cam, d = scene.cameras[ref], scene.depths[ref]
    ys, xs = np.nonzero(d > 0)
    src = scene.pairs[ref][0]
    # Pushing the source's depths out by 0.4% (reprojection error stays < 1 px here)
    # or 2% moves the reprojected depths by about that much.
    counts = {}
    for scale, rel in [(1.0, 0.01), (1.004, 0.01), (1.02, 0.01), (1.02, 0.03)]:
        srcs = [(scene.cameras[src], prepare_depth(scene.depths[src] * scale))]
        c, _ = check_consistency(cam, xs, ys, d[ys, xs], srcs, 50.0, rel)
        counts[scale, rel] = c.mean()
    assert counts[1.0, 0.01] > 0.8
    assert counts[1.004, 0.01] > 0.8 * counts[1.0, 0.01]
    assert counts[1.02, 0.01] < 0.02
    assert counts[1.02, 0.03] > 0.8 * counts[1.0, 0.01]


def test_reprojection_threshold():
    scene = make_scene(9, 80, 60, 5, spread_deg=8)
    ref = 4
    cam, d = scene.cameras[ref], scene.depths[ref]
    ys, xs = np.nonzero(d > 0)
    src = scene.pairs[ref][0]
    # Source depths 10% too far (relative test switched off with rel_depth=1): with
    # this ~84-unit baseline the round trip misses by 1-2 px.
    far = [(scene.cameras[src], prepare_depth(scene.depths[src] * 1.1))]
    exact = [(scene.cameras[src], prepare_depth(scene.depths[src]))]
    frac = {
        (name, px): check_consistency(cam, xs, ys, d[ys, xs], srcs, px, 1.0)[0].mean()
        for name, srcs in (("exact", exact), ("far", far))
        for px in (1.0, 2.0, 5.0)
    }
    assert frac["exact", 1.0] > 0.8
    assert frac["far", 1.0] < 0.05 < 0.3 < frac["far", 2.0] < 0.8 < frac["far", 5.0]


def test_consistency_sum_is_the_reprojected_depths():
    scene = make_scene(9, 80, 60, 5, spread_deg=8)
    ref = 4
    cam, d = scene.cameras[ref], scene.depths[ref]
    ys, xs = np.nonzero(d > 0)
    srcs = [(scene.cameras[s], prepare_depth(scene.depths[s])) for s in scene.pairs[ref]]
    counts, sums = check_consistency(cam, xs, ys, d[ys, xs], srcs, 1.0, 0.01)
    assert counts.max() == len(srcs)
    full = counts == len(srcs)
    # Exact depths: the mean reprojected depth is the pixel's own depth to ~1e-4.
    rel = np.abs(sums[full] / counts[full] / d[ys, xs][full] - 1)
    assert np.median(rel) < 1e-4 and rel.max() < 0.01
    assert np.all(sums[counts == 0] == 0)


def test_non_finite_depths_are_dropped_and_counted(noisy):
    scene, depths, confs = noisy
    bad = {v: d.copy() for v, d in depths.items()}
    bad[0][5:10, 5:15] = np.nan
    bad[0][20, :] = np.inf
    bad[4][30:40, 30:40] = -np.inf
    confs_bad = {v: c.copy() for v, c in confs.items()}
    confs_bad[1][0, :10] = np.nan
    pts, _, stats = fuse_depth_maps(scene.cameras, bad, confs_bad, None, scene.pairs, FusionOptions(keep_masks=True))
    assert np.isfinite(pts).all()
    by_view = {s.view: s for s in stats}
    assert by_view[0].nonfinite_depth == 50 + 80
    assert by_view[4].nonfinite_depth == 100
    assert by_view[1].nonfinite_conf == 10
    assert by_view[2].nonfinite_depth == 0
    assert not by_view[0].masks["final"][5:10, 5:15].any() and not by_view[0].masks["final"][20].any()
    # A NaN region in a source only costs votes: no view gains points from it.
    clean = {s.view: s.points for s in fuse_depth_maps(scene.cameras, depths, confs, None, scene.pairs)[2]}
    for v, s in by_view.items():
        assert s.points <= clean[v]
    assert sum(s.points for s in stats) < sum(clean.values())


def test_missing_sources_are_reported(noisy):
    scene, depths, confs = noisy
    pairs = {0: [1, 2, 99, 3], 1: [0, 2, 3]}
    _, _, stats = fuse_depth_maps(scene.cameras, depths, confs, None, pairs)
    assert stats[0].sources == [1, 2, 3] and stats[0].missing_sources == [99]
    assert stats[1].missing_sources == []
    assert [s.view for s in stats] == [0, 1]


def test_upsample_and_voxel(noisy):
    scene = make_scene(9, 80, 60, 5, spread_deg=8)
    ones = {v: np.ones_like(d) for v, d in scene.depths.items()}
    base, _, _ = fuse_depth_maps(scene.cameras, scene.depths, ones, None, scene.pairs)
    # Twice the map size: four times the pixels (less at silhouettes), on the surface.
    up, _, _ = fuse_depth_maps(scene.cameras, scene.depths, ones, None, scene.pairs, FusionOptions(upsample=2))
    assert 3.5 < len(up) / len(base) < 4.2
    assert np.percentile(scene.distance(up), 99) < 2 * np.percentile(scene.distance(base), 99)
    scene, depths, confs = noisy
    base, _, _ = fuse_depth_maps(scene.cameras, depths, confs, None, scene.pairs)
    vox, vcol, _ = fuse_depth_maps(scene.cameras, depths, confs, None, scene.pairs, FusionOptions(voxel=10.0))
    assert 0 < len(vox) < len(base) / 4
    assert len(np.unique(np.floor(vox / 10.0), axis=0)) == len(vox) and vcol.shape == vox.shape


def test_voxel_downsample_means():
    pts = np.array([[0.1, 0.1, 0.1], [0.3, 0.3, 0.3], [1.5, 0.2, 0.2]], np.float32)
    rgb = np.array([[0, 0, 0], [100, 50, 10], [7, 7, 7]], np.uint8)
    p, c = voxel_downsample(pts, rgb, 1.0)
    assert np.allclose(p, [[0.2, 0.2, 0.2], [1.5, 0.2, 0.2]]) and c.tolist() == [[50, 25, 5], [7, 7, 7]]
    with pytest.raises(ValueError):
        voxel_downsample(pts, rgb, 0.0)


def test_colours_come_from_the_true_image_location():
    h, w = 12, 16
    img = np.zeros((4 * h, 4 * w, 3), np.uint8)
    yy, xx = np.mgrid[0 : 4 * h, 0 : 4 * w]
    img[..., 0], img[..., 1], img[..., 2] = xx, yy, (xx + yy) % 256
    x = np.array([0, 3, 15]), np.array([0, 7, 11])
    rgb = sample_colors(img, x[0], x[1], (h, w))
    assert rgb.tolist() == [[0, 0, 0], [12, 28, 40], [60, 44, 104]]
    # float images in [0, 1] give the same bytes
    assert np.array_equal(sample_colors(img.astype(np.float32) / 255, x[0], x[1], (h, w)), rgb)


def test_colours_are_the_same_from_stored_and_unit_range_pixels():
    """pva-fuse hands over photos as stored (uint8, uint16); the colours equal those
    of the float image in [0, 1], at whole pixels and between them."""
    from pvamvs.core.images import to_unit_range

    rng = np.random.default_rng(3)
    img8 = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    img16 = rng.integers(0, 65536, (30, 40, 3), dtype=np.uint16)
    for img in (img8, img16):
        for shape in ((10, 10), (7, 9)):  # 1/3 and 1/4 of the image (whole pixels); 30/7 x 40/9 (between them)
            ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]]
            want = sample_colors(to_unit_range(img), xs.ravel(), ys.ravel(), shape)
            assert np.array_equal(sample_colors(img, xs.ravel(), ys.ravel(), shape), want)
    ys, xs = np.mgrid[0:10, 0:10]
    assert np.array_equal(sample_colors(img8, xs.ravel(), ys.ravel(), (10, 10)), img8[3 * ys.ravel(), 4 * xs.ravel()])


def test_colours_in_the_cloud(noisy):
    scene, depths, confs = noisy
    images = {v: np.full((240, 320, 3), v * 20, np.uint8) for v in depths}
    pts, rgb, stats = fuse_depth_maps(scene.cameras, depths, confs, lambda v: images[v], scene.pairs)
    start = 0
    for s in stats:
        assert np.all(rgb[start : start + s.points] == s.view * 20)
        start += s.points


def test_map_camera_and_backproject():
    cam = Camera(np.array([[800.0, 0, 320], [0, 800, 240], [0, 0, 1]]), np.eye(4))
    m = map_camera(cam, (640, 480), (120, 160))
    assert np.allclose(m.K, [[200, 0, 80], [0, 200, 60], [0, 0, 1]])
    p = backproject(m, np.array([80.0, 180.0]), np.array([60.0, 60.0]), np.array([2.0, 4.0]))
    assert np.allclose(p, [[0, 0, 2], [2, 0, 4]], atol=1e-6)  # float32 camera factors


def test_options_are_validated():
    for bad in (
        {"reproj": 0},
        {"rel_depth": -1},
        {"min_views": -1},
        {"upsample": 0},
        {"voxel": 0.0},
        {"max_sources": 0},
        {"workers": 0},
    ):
        with pytest.raises(ValueError):
            FusionOptions(**bad)


def _reference_check(cam, xs, ys, d, sources, reproj, rel_depth):
    """MVSNet_pytorch's reprojection (tests/naive_fusion.py) on a pixel list: counts and sums."""
    K_r, E_r = cam.K.astype(np.float32), cam.extrinsic.astype(np.float32)
    xs, ys, d = np.asarray(xs, np.float64), np.asarray(ys, np.float64), np.asarray(d, np.float32)
    counts = np.zeros(len(xs), np.int32)
    sums = np.zeros(len(xs), np.float32)
    for src_cam, src in sources:
        K_s, E_s = src_cam.K.astype(np.float32), src_cam.extrinsic.astype(np.float32)
        pts = np.linalg.inv(K_r) @ (np.vstack([xs, ys, np.ones_like(xs)]) * d)
        proj = K_s @ ((E_s @ np.linalg.inv(E_r)) @ np.vstack([pts, np.ones_like(xs)]))[:3]
        uv = proj[:2] / proj[2:3]
        sampled = cv2.remap(src, uv[0].astype(np.float32)[None], uv[1].astype(np.float32)[None], cv2.INTER_LINEAR)[0]
        back = np.linalg.inv(K_s) @ (np.vstack([uv, np.ones_like(xs)]) * sampled)
        back = (E_r @ np.linalg.inv(E_s)) @ np.vstack([back, np.ones_like(xs)])
        d_back = back[2].astype(np.float32)
        pr = K_r @ back[:3]
        xb, yb = (pr[0] / pr[2]).astype(np.float32), (pr[1] / pr[2]).astype(np.float32)
        ok = (np.sqrt((xb - xs) ** 2 + (yb - ys) ** 2) < reproj) & (np.abs(d_back - d) / d < np.float32(rel_depth))
        counts += ok
        sums += np.where(ok, d_back, np.float32(0))
    return counts, sums


@pytest.mark.parametrize("case", ["pixels", "half_pixels", "nonpositive_depth"])
def test_kernel_decides_as_the_reference(noisy, case, monkeypatch):
    """check_consistency's shortcuts (float32 reprojection error with the reference's
    test redone near the threshold, the relative test as one comparison) and their
    fallbacks against the reference's formula; the pixel list spans several chunks."""
    monkeypatch.setattr(geometry, "CHUNK", 1000)
    scene, depths, _ = noisy
    ref = 4
    cam, d = scene.cameras[ref], depths[ref]
    ys, xs = np.nonzero(np.isfinite(d) & (d > 0))
    dd = d[ys, xs]
    srcs = [(scene.cameras[s], prepare_depth(depths[s])) for s in scene.pairs[ref]]
    x, y = xs, ys
    if case == "half_pixels":
        x, y = xs + 0.5, ys + 0.25  # not float32-exact: the float64 reprojection test
    elif case == "nonpositive_depth":
        dd = dd.copy()
        dd[::97] = -dd[::97]  # no exact relative threshold: the reference's division
    counts, sums = check_consistency(cam, x, y, dd, srcs, 1.0, 0.01)
    ref_counts, ref_sums = _reference_check(cam, x, y, dd, srcs, 1.0, 0.01)
    assert len(xs) > 3000 and counts.sum() > len(xs)
    assert np.array_equal(counts, ref_counts) and np.array_equal(sums, ref_sums)


def test_workspace_reuse_and_remap_rows(noisy, monkeypatch):
    """One workspace reused over views of different sizes (as fuse_depth_maps does per
    thread), with chunks and remap rows smaller than the pixel list, decides as fresh
    single-chunk calls."""
    scene, depths, _ = noisy
    ws = geometry.Workspace(700 * 5)
    monkeypatch.setattr(geometry, "_REMAP_ROW", 333)
    for ref in (4, 0, 7):
        d = depths[ref]
        ys, xs = np.nonzero(np.isfinite(d) & (d > 0))
        keep = slice(None, None, 1 + ref % 3)  # different sizes per view
        ys, xs = ys[keep], xs[keep]
        srcs = [(scene.cameras[s], prepare_depth(depths[s])) for s in scene.pairs[ref]]
        got = check_consistency(scene.cameras[ref], xs, ys, d[ys, xs], srcs, 1.0, 0.01, workspace=ws)
        want = _reference_check(scene.cameras[ref], xs, ys, d[ys, xs], srcs, 1.0, 0.01)
        assert len(xs) > 2 * 700 and got[0].sum() > len(xs)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    with pytest.raises(ValueError, match="cannot hold one pixel"):
        check_consistency(scene.cameras[4], xs, ys, d[ys, xs], srcs, 1.0, 0.01, workspace=geometry.Workspace(2))


def test_kernel_ties_at_the_thresholds(noisy):
    """Thresholds equal to pairs' own reprojection error or relative depth difference
    (ties, where only the exact tests decide right), many of them."""
    scene, depths, _ = noisy
    ref = 4
    cam, d = scene.cameras[ref], depths[ref]
    ys, xs = np.nonzero(np.isfinite(d) & (d > 0))
    dd = d[ys, xs]
    src = [(scene.cameras[scene.pairs[ref][0]], prepare_depth(depths[scene.pairs[ref][0]]))]
    # The reference's error and relative difference per pixel, from the same formula.
    K, E = cam.K.astype(np.float32), cam.extrinsic.astype(np.float32)
    Ks, Es = src[0][0].K.astype(np.float32), src[0][0].extrinsic.astype(np.float32)
    x0, y0, one = xs.astype(np.float64), ys.astype(np.float64), np.ones(len(xs))
    pts = np.linalg.inv(K) @ (np.vstack([x0, y0, one]) * dd)
    proj = Ks @ ((Es @ np.linalg.inv(E)) @ np.vstack([pts, one]))[:3]
    uv = proj[:2] / proj[2:3]
    smp = cv2.remap(src[0][1], uv[0].astype(np.float32)[None], uv[1].astype(np.float32)[None], cv2.INTER_LINEAR)[0]
    back = (E @ np.linalg.inv(Es)) @ np.vstack([np.linalg.inv(Ks) @ (np.vstack([uv, one]) * smp), one])
    pr = K @ back[:3]
    err = np.sqrt(((pr[0] / pr[2]).astype(np.float32) - x0) ** 2 + ((pr[1] / pr[2]).astype(np.float32) - y0) ** 2)
    rd = np.abs(back[2].astype(np.float32) - dd) / dd
    fin = np.isfinite(err) & np.isfinite(rd) & (err < 5) & (rd < 0.1)
    rng = np.random.default_rng(0)
    for i in rng.choice(np.flatnonzero(fin), 25, replace=False):
        for reproj, rel in ((float(err[i]), 1.0), (100.0, float(rd[i]))):
            c, s = check_consistency(cam, xs, ys, dd, src, reproj, rel)
            rc, rs = _reference_check(cam, xs, ys, dd, src, reproj, rel)
            assert np.array_equal(c, rc) and np.array_equal(s, rs), (reproj, rel)


def test_relative_threshold_is_the_division():
    from pvamvs.fusion.geometry import _rel_threshold

    rng = np.random.default_rng(5)
    d = np.concatenate([rng.uniform(0.1, 2000, 20000), 2.0 ** rng.integers(-20, 20, 2000)]).astype(np.float32)
    for tol in (0.01, 0.005, 0.003, 0.5, 0.25, 1.0, 0.3, 1e-4):
        t = _rel_threshold(d, tol)
        tol32 = np.float32(tol)
        for step in range(-3, 4):
            a = (t.view(np.int32) + step).view(np.float32)
            assert np.array_equal(a / d < tol32, a < t), (tol, step)
    assert _rel_threshold(np.array([1.0, 0.0], np.float32), 0.01) is None
    assert _rel_threshold(np.array([1.0, np.nan], np.float32), 0.01) is None
