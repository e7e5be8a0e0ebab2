"""MMP on a scene whose answer is known: a sphere before a plane, 9 views.

Level 0 (96x72) has a "textureless patch" -- the sphere where x > 20 and y > 0 -- in
which every view's depth is garbage with confidence 0.2; level 1 (48x36) is right
there with confidence 0.95. Both levels carry 0.1% depth noise.
"""
from __future__ import annotations

import numpy as np
import pytest
from fusion_scenes import SyntheticScene, make_scene
from scipy.spatial import cKDTree

from pvamvs.fusion.filter_fuse import FusionOptions, fuse_depth_maps
from pvamvs.fusion.geometry import backproject
from pvamvs.fusion.mmp import MMPOptions, mmp_aggregate

W, H = 96, 72
DELTA = 2.0  # scene units; a level-0 pixel is ~3.4 units wide on the sphere


def in_patch(p: np.ndarray) -> np.ndarray:
    return (p[:, 0] > 20) & (p[:, 1] > 0) & (np.linalg.norm(p, axis=1) < 101)


@pytest.fixture(scope="module")
def pyramid():
    scene = make_scene(9, W, H, 6, spread_deg=10)
    rng = np.random.default_rng(1)
    gt_points, d0, c0, d1, c1, holes = [], {}, {}, {}, {}, {}
    for v, cam in scene.cameras.items():
        gt = scene.depths[v]
        ys, xs = np.nonzero(gt > 0)
        pts = backproject(cam, xs, ys, gt[ys, xs])
        gt_points.append(pts)
        patch = np.zeros(gt.shape, bool)
        patch[ys, xs] = in_patch(pts)
        d = gt * (1 + 0.001 * rng.standard_normal(gt.shape))
        d[patch] = rng.uniform(450, 750, patch.sum())
        c = np.full(gt.shape, 0.95)
        c[patch] = 0.2
        d0[v], c0[v], holes[v] = d.astype(np.float32), c.astype(np.float32), patch
        coarse = SyntheticScene.render(cam.scaled(0.5), (H // 2, W // 2))
        d1[v] = (coarse * (1 + 0.001 * rng.standard_normal(coarse.shape))).astype(np.float32)
        c1[v] = np.full(coarse.shape, 0.95, np.float32)
    return scene, np.concatenate(gt_points), (d0, c0), (d1, c1), holes


def quality(scene, gt_points, cloud):
    """Completeness: GT samples with a cloud point within DELTA; accuracy: the cloud's
    mean distance to the true surface and its fraction within DELTA (precision)."""
    near, _ = cKDTree(cloud).query(gt_points)
    dist = scene.distance(cloud)
    patch = in_patch(gt_points)
    return {
        "completeness": float((near < DELTA).mean()),
        "patch_completeness": float((near[patch] < DELTA).mean()),
        "accuracy_mean": float(dist.mean()),
        "precision": float((dist < DELTA).mean()),
    }


def test_mmp_fills_holes_raises_completeness_and_keeps_accuracy(pyramid):
    scene, gt_points, level0, level1, holes = pyramid
    opt = FusionOptions(conf=0.9)
    base, _, _ = fuse_depth_maps(scene.cameras, *level0, None, scene.pairs, opt)
    depths, confs, stats = mmp_aggregate(scene.cameras, [level0, level1], scene.pairs)
    refined, _, _ = fuse_depth_maps(scene.cameras, depths, confs, None, scene.pairs, opt)
    q0, q1 = quality(scene, gt_points, base), quality(scene, gt_points, refined)
    # Measured: completeness 0.771 -> 0.829 (patch 0.021 -> 0.849); mean distance to
    # the surface 0.1555 -> 0.1540; precision 0.99985 -> 0.99992.
    assert q0["patch_completeness"] < 0.05
    assert q1["patch_completeness"] > 0.80
    assert q1["completeness"] > q0["completeness"] + 0.05
    assert q1["accuracy_mean"] <= q0["accuracy_mean"]
    assert q1["precision"] >= q0["precision"]
    # 3,674 of the 4,342 hole pixels under a confident level 1 are filled (the rest
    # straddle the sphere's silhouette or fail the check), each to within the noise.
    assert sum(s.candidates for s in stats) == 4342
    assert 3500 <= sum(s.replaced for s in stats) <= 3800
    for v in scene.cameras:
        filled = depths[v] != level0[0][v]
        assert filled.sum() and not (filled & ~holes[v]).any()
        err = np.abs(depths[v][filled] / scene.depths[v][filled] - 1)
        assert err.max() < 0.01
        assert np.all(confs[v][filled] > 0.9)


def test_mmp_keeps_confident_pixels_and_inputs(pyramid):
    scene, _, level0, level1, holes = pyramid
    before = {v: d.copy() for v, d in level0[0].items()}
    depths, confs, _ = mmp_aggregate(scene.cameras, [level0, level1], scene.pairs)
    for v in scene.cameras:
        assert np.array_equal(level0[0][v], before[v]), "input modified"
        keep = ~holes[v]
        assert np.array_equal(depths[v][keep], level0[0][v][keep])
        assert np.array_equal(confs[v][keep], level0[1][v][keep])


def test_mmp_needs_the_geometric_check(pyramid):
    """A confident, smooth but wrong level 1 -- each view's depths scaled by its own
    factor, 2% apart -- passes every other test, and the check fills nothing."""
    scene, _, level0, level1, _ = pyramid
    wrong = {v: d * np.float32(1 + 0.02 * (i - 4)) for i, (v, d) in enumerate(level1[0].items())}
    _, _, stats = mmp_aggregate(scene.cameras, [level0, (wrong, level1[1])], scene.pairs)
    assert sum(s.candidates for s in stats) == 4342
    assert sum(s.replaced for s in stats) == 0
    # and eps_high above level 1's confidence turns MMP off
    _, _, stats = mmp_aggregate(scene.cameras, [level0, level1], scene.pairs, MMPOptions(eps_high=0.96))
    assert sum(s.candidates for s in stats) == 0


def test_mmp_cascades_from_the_coarsest_level(pyramid):
    """Level 1 has the same hole; level 2 fills it, and the refined level 1 fills level 0."""
    scene, _, level0, level1, _ = pyramid
    d1, c1 = {}, {}
    d2, c2 = {}, {}
    for v, cam in scene.cameras.items():
        coarse_cam = cam.scaled(0.5)
        ys, xs = np.nonzero(level1[0][v] > 0)
        hole = in_patch(backproject(coarse_cam, xs, ys, level1[0][v][ys, xs]))
        d, c = level1[0][v].copy(), level1[1][v].copy()
        d[ys[hole], xs[hole]] = 1.0
        c[ys[hole], xs[hole]] = 0.1
        d1[v], c1[v] = d, c
        d2[v] = SyntheticScene.render(cam.scaled(0.25), (H // 4, W // 4))
        c2[v] = np.full(d2[v].shape, 0.95, np.float32)
    two, _, _ = mmp_aggregate(scene.cameras, [level0, (d1, c1)], scene.pairs)
    three, _, stats = mmp_aggregate(scene.cameras, [level0, (d1, c1), (d2, c2)], scene.pairs)
    filled2 = sum(int((two[v] != level0[0][v]).sum()) for v in scene.cameras)
    filled3 = sum(int((three[v] != level0[0][v]).sum()) for v in scene.cameras)
    assert {s.level for s in stats} == {0, 1}
    assert filled2 < 300 < 2000 < filled3


def test_mmp_thresholds_follow_the_models_photometric_threshold(pyramid):
    """A model whose confidences run on another scale (calibrated fusion threshold 0.5
    instead of 0.9) gets the same MMP: its thresholds scale with the threshold."""
    scene, _, level0, level1, _ = pyramid
    assert MMPOptions().for_threshold(0.9) == MMPOptions(eps_low=0.5, eps_high=0.9)
    assert MMPOptions(eps_low=0.2).for_threshold(0.5) == MMPOptions(eps_low=0.2, eps_high=0.5)
    scale = np.float32(0.5 / 0.9)
    scaled = [({v: d for v, d in lv[0].items()}, {v: c * scale for v, c in lv[1].items()}) for lv in (level0, level1)]
    reference, _, ref_stats = mmp_aggregate(scene.cameras, [level0, level1], scene.pairs)
    depths, _, stats = mmp_aggregate(scene.cameras, scaled, scene.pairs, MMPOptions().for_threshold(0.5))
    assert sum(s.replaced for s in stats) == sum(s.replaced for s in ref_stats) > 3000
    assert all(np.array_equal(depths[v], reference[v]) for v in scene.cameras)
    _, _, fixed = mmp_aggregate(scene.cameras, scaled, scene.pairs, MMPOptions(eps_low=0.5, eps_high=0.9))
    assert sum(s.replaced for s in fixed) == 0  # the paper's 0.9 is above every confidence of this model
