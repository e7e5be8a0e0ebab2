"""Tanks-and-Temples mode: polygon crop, alignment, voxel down-sampling, precision/recall/F."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from pvamvs.core.errors import InputError
from pvamvs.evaluation import CropVolume, EmptyCloudError, tanks_metrics
from pvamvs.evaluation.tanks import (
    TANKS_TAU,
    apply_transform,
    crop_from_json,
    load_alignment,
    load_crop,
    scene_tau,
    voxel_downsample,
)


def crop_json(polygon, axis="Z", lo=-1.0, hi=1.0):
    # The layout of the toolbox's scene files (e.g. Barn.json), as Open3D writes them.
    return {
        "axis_max": hi,
        "axis_min": lo,
        "bounding_polygon": [list(map(float, p)) for p in polygon],
        "class_name": "SelectionPolygonVolume",
        "orthogonal_axis": axis,
        "version_major": 1,
        "version_minor": 0,
    }


SQUARE = [[0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]]


def winding_inside(poly_uv, pts_uv):
    """Independent oracle: non-zero winding number (same as even-odd for a simple polygon)."""
    wn = np.zeros(len(pts_uv), dtype=int)
    for i in range(len(poly_uv)):
        (x0, y0), (x1, y1) = poly_uv[i], poly_uv[(i + 1) % len(poly_uv)]
        side = (x1 - x0) * (pts_uv[:, 1] - y0) - (pts_uv[:, 0] - x0) * (y1 - y0)
        up = (y0 <= pts_uv[:, 1]) & (y1 > pts_uv[:, 1]) & (side > 0)
        down = (y0 > pts_uv[:, 1]) & (y1 <= pts_uv[:, 1]) & (side < 0)
        wn += up.astype(int) - down.astype(int)
    return wn != 0


def test_crop_square_and_inclusive_axis_range():
    crop = crop_from_json(crop_json(SQUARE, lo=-1.0, hi=2.0))
    pts = np.array([
        [2.0, 2.0, 0.0],  # inside
        [5.0, 2.0, 0.0],  # right of the square
        [2.0, 2.0, 2.0],  # on axis_max: kept (inclusive)
        [2.0, 2.0, -1.0],  # on axis_min: kept
        [2.0, 2.0, 2.0001],  # above the range
        [-0.1, 2.0, 0.0],
    ])
    np.testing.assert_array_equal(crop.contains(pts), [True, False, True, True, False, False])


def test_crop_concave_polygon():
    # A "U": the notch between the arms is outside although it is inside the hull.
    u_shape = [[0, 0, 0], [6, 0, 0], [6, 6, 0], [4, 6, 0], [4, 2, 0], [2, 2, 0], [2, 6, 0], [0, 6, 0]]
    crop = crop_from_json(crop_json(u_shape))
    pts = np.array([[1.0, 5.0, 0.0], [3.0, 5.0, 0.0], [5.0, 5.0, 0.0], [3.0, 1.0, 0.0]])
    np.testing.assert_array_equal(crop.contains(pts), [True, False, True, True])


@pytest.mark.parametrize("axis, uvw", [("X", (1, 2, 0)), ("Y", (0, 2, 1)), ("z", (0, 1, 2))])
def test_crop_orthogonal_axis_selects_the_plane(axis, uvw):
    u, v, w = uvw
    poly = np.zeros((4, 3))
    poly[:, u] = [0, 4, 4, 0]
    poly[:, v] = [0, 0, 4, 4]
    crop = crop_from_json(crop_json(poly, axis=axis, lo=0.0, hi=1.0))
    inside = np.zeros(3)
    inside[[u, v, w]] = [1.0, 3.0, 0.5]
    outside_w = inside.copy()
    outside_w[w] = 1.5
    outside_u = inside.copy()
    outside_u[u] = 5.0
    np.testing.assert_array_equal(crop.contains(np.stack([inside, outside_w, outside_u])), [True, False, False])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(3, 12))
def test_crop_matches_winding_number_on_star_polygons(seed, k):
    rng = np.random.default_rng(seed)
    # Sorted angles with random radii: a simple (possibly concave) polygon.
    ang = np.sort(rng.uniform(0, 2 * math.pi, k))
    rad = rng.uniform(0.5, 3.0, k)
    poly = np.stack([rad * np.cos(ang), rad * np.sin(ang), np.zeros(k)], 1)
    crop = CropVolume(polygon=poly, orthogonal_axis="Z", axis_min=-10.0, axis_max=10.0)
    pts = rng.uniform(-3.5, 3.5, (400, 3))
    np.testing.assert_array_equal(crop.contains(pts), winding_inside(poly[:, :2], pts[:, :2]))


@pytest.mark.parametrize(
    "spread, voxel",
    [
        (0.0, 0.3),
        # Clusters 1e6 apart at a 1e-3 voxel: more voxels than one int64 key can number,
        # so the row-wise grouping path runs.
        (1e6, 1e-3),
    ],
)
def test_voxel_downsample_matches_direct_grouping(spread, voxel):
    rng = np.random.default_rng(2)
    pts = rng.uniform(-1, 1, (3000, 3)) * (1.0 if spread == 0.0 else voxel * 3)
    pts[::2] += spread
    origin = pts.min(axis=0) - voxel / 2
    groups: dict[tuple, list] = {}
    for p in pts:
        groups.setdefault(tuple(np.floor((p - origin) / voxel).astype(int)), []).append(p)
    want = np.array([np.mean(g, axis=0) for g in groups.values()])
    got = voxel_downsample(pts, voxel)
    assert len(got) == len(want)
    key = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731
    np.testing.assert_allclose(key(got), key(want), rtol=1e-14, atol=1e-12)
    # Points summed in coordinate order: a shuffled cloud gives bit-identical centroids.
    np.testing.assert_array_equal(voxel_downsample(pts[rng.permutation(len(pts))], voxel), got)


def rigid(angle, t):
    c, s = math.cos(angle), math.sin(angle)
    m = np.eye(4)
    m[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    m[:3, 3] = t
    return m


def test_alignment_is_applied_to_the_prediction():
    axis = np.arange(0.0, 3.0, 0.5)
    gt = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    align = rigid(0.3, [1.0, -2.0, 0.5])
    pred = apply_transform(gt, np.linalg.inv(align))  # the reconstruction's own frame
    m = tanks_metrics(pred, gt, tau=0.05, transform=align)
    assert m["precision"] == m["recall"] == m["fscore"] == 1.0
    assert m["accuracy"] < 1e-12 and m["completeness"] < 1e-12
    unaligned = tanks_metrics(pred, gt, tau=0.05)
    assert unaligned["fscore"] < 0.5


def test_homogeneous_divide_like_open3d():
    m = np.eye(4) * 2.0  # w = 2: scales by 2 / 2 = 1
    np.testing.assert_allclose(apply_transform(np.array([[1.0, 2.0, 3.0]]), m), [[1.0, 2.0, 3.0]])
    bad = np.eye(4)
    bad[3, 3] = 0.0
    with pytest.raises(ValueError, match="infinity"):
        apply_transform(np.zeros((1, 3)), bad)


def test_tanks_matches_direct_computation():
    rng = np.random.default_rng(5)
    gt = rng.uniform(-2, 6, (1500, 3))
    pred = gt[:900] + rng.normal(scale=0.02, size=(900, 3))
    align = rigid(-0.1, [0.2, 0.1, 0.0])
    pred_local = apply_transform(pred, np.linalg.inv(align))
    crop = crop_from_json(crop_json(SQUARE, lo=-1.0, hi=3.0))
    tau = 0.05
    m = tanks_metrics(pred_local, gt, tau, crop=crop, transform=align, max_dist=0.5)
    # Oracle: the toolbox's steps, with brute-force distances.
    p = apply_transform(pred_local, align)
    p = voxel_downsample(p[crop.contains(p)], tau / 2)
    g = voxel_downsample(gt[crop.contains(gt)], tau / 2)
    d = cdist(p, g)
    d1, d2 = d.min(axis=1), d.min(axis=0)
    assert m["points"] == {"pred": len(p), "gt": len(g)}
    assert m["precision"] == pytest.approx((d1 < tau).mean())
    assert m["recall"] == pytest.approx((d2 < tau).mean())
    assert m["accuracy"] == pytest.approx(np.minimum(d1, 0.5).mean(), rel=1e-12)
    assert m["completeness"] == pytest.approx(np.minimum(d2, 0.5).mean(), rel=1e-12)
    assert 0.1 < m["recall"] < 0.9 and m["precision"] > 0.5  # the crop and the partial pred both bit


def test_tanks_stable_under_point_order():
    rng = np.random.default_rng(6)
    gt = rng.uniform(0, 4, (800, 3))
    pred = gt + rng.normal(scale=0.05, size=gt.shape)
    crop = crop_from_json(crop_json(SQUARE, lo=0.0, hi=3.0))
    a = tanks_metrics(pred, gt, 0.1, crop=crop)
    b = tanks_metrics(pred[rng.permutation(800)], gt[rng.permutation(800)], 0.1, crop=crop)
    assert a == b


def test_tanks_empty_crop_names_the_side():
    crop = crop_from_json(crop_json(SQUARE))
    inside = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 0.0]])
    with pytest.raises(EmptyCloudError) as info:
        tanks_metrics(inside + 10.0, inside, 0.1, crop=crop)
    assert info.value.which == "pred"
    with pytest.raises(EmptyCloudError) as info:
        tanks_metrics(inside, inside + 10.0, 0.1, crop=crop)
    assert info.value.which == "gt"


def test_crop_and_alignment_files(tmp_path):
    (tmp_path / "Barn.json").write_text(json.dumps(crop_json(SQUARE, axis="Y", lo=-2.0, hi=5.0)))
    crop = load_crop(tmp_path / "Barn.json")
    assert crop.orthogonal_axis == "Y" and (crop.axis_min, crop.axis_max) == (-2.0, 5.0)
    np.testing.assert_array_equal(crop.polygon, np.array(SQUARE, float))
    m = rigid(0.5, [1, 2, 3])
    (tmp_path / "Barn_trans.txt").write_text("\n".join(" ".join(f"{v:.17g}" for v in row) for row in m) + "\n")
    np.testing.assert_array_equal(load_alignment(tmp_path / "Barn_trans.txt"), m)


@pytest.mark.parametrize(
    "content, match",
    [
        ("{not json", "not valid JSON"),
        (json.dumps({"class_name": "PointCloud"}), "class_name"),
        (json.dumps({k: v for k, v in crop_json(SQUARE).items() if k != "axis_min"}), "'axis_min'"),
        (json.dumps(crop_json(SQUARE[:2])), "3 or more"),
        (json.dumps(crop_json(SQUARE, axis="W")), "orthogonal_axis"),
    ],
)
def test_bad_crop_files(tmp_path, content, match):
    path = tmp_path / "crop.json"
    path.write_text(content)
    with pytest.raises(InputError, match=match) as info:
        load_crop(path)
    assert info.value.path == str(path)


def test_bad_alignment_files(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1 0 0\n0 1 0\n0 0 1\n")
    with pytest.raises(InputError, match="found 9 numbers"):
        load_alignment(path)
    path.write_text("1 0 0 0 x 1 0 0 0 0 1 0 0 0 0 1")
    with pytest.raises(InputError, match="not a number"):
        load_alignment(path)
    with pytest.raises(InputError, match="cannot read"):
        load_alignment(tmp_path / "missing.txt")


def test_scene_tau_table():
    assert scene_tau("Barn") == 0.01 and scene_tau("ignatius") == 0.003
    assert scene_tau("Family") is None  # intermediate scenes have no public GT or tau
    assert len(TANKS_TAU) == 7
