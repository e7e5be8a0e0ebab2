"""DTU mode: thinning, observation mask, plane, outlier rule, on synthetic .mat files."""
from __future__ import annotations

import numpy as np
import pytest
import scipy.io
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from pvamvs.core.errors import InputError
from pvamvs.evaluation import EmptyCloudError, ObsMask, dtu_metrics
from pvamvs.evaluation.dtu import (
    above_plane,
    in_obs_mask,
    in_search_box,
    load_obs_mask,
    load_plane,
    reduce_points,
    visiting_order,
)


def sequential_reduce(points, min_dist, visit):
    """reducePts_haa as the Matlab loop writes it: one point at a time in visiting order."""
    tree = cKDTree(points)
    keep = np.ones(len(points), dtype=bool)
    for i in visit:
        if keep[i]:
            keep[tree.query_ball_point(points[i], min_dist)] = False
            keep[i] = True
    return np.flatnonzero(keep)


def sorted_rows(points):
    return points[np.lexsort(points.T[::-1])]


def write_mask(path, mask, bb, res):
    scipy.io.savemat(path, {"ObsMask": mask.astype(np.uint8), "BB": np.asarray(bb, float), "Res": np.array([[res]])})


# --- thinning ---------------------------------------------------------------------------


@pytest.mark.parametrize("chunk", [1, 7, 64, 1 << 16])
def test_reduce_equals_the_sequential_loop(chunk):
    # Dense enough that most points have several neighbours within the radius, so the
    # chunk seams and the in-chunk rounds both matter.
    pts = np.random.default_rng(3).random((400, 3))
    want = sequential_reduce(pts, 0.2, visiting_order(pts, seed=5))
    got = reduce_points(pts, 0.2, seed=5, chunk=chunk)
    np.testing.assert_array_equal(got, want)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 150),
    seed=st.integers(0, 1000),
    chunk=st.integers(1, 40),
    radius=st.floats(0.05, 0.5),
)
def test_reduce_equals_sequential_loop_hypothesis(n, seed, chunk, radius):
    rng = np.random.default_rng(seed)
    # Rounded coordinates create exact duplicates and ties at the radius.
    pts = np.round(rng.random((n, 3)), 1)
    want = sequential_reduce(pts, radius, visiting_order(pts, seed))
    np.testing.assert_array_equal(reduce_points(pts, radius, seed=seed, chunk=chunk), want)


def test_reduce_spacing_and_coverage():
    pts = np.random.default_rng(4).random((2000, 3)) * 2.0
    kept = pts[reduce_points(pts, 0.2)]
    assert pdist(kept).min() > 0.2  # no two kept points within the radius
    d, _ = cKDTree(kept).query(pts)
    assert d.max() <= 0.2  # every dropped point had a kept point within the radius
    assert 50 < len(kept) < 2000


def test_reduce_keeps_the_same_points_in_any_input_order():
    rng = np.random.default_rng(6)
    pts = rng.random((800, 3))
    a = pts[reduce_points(pts, 0.15, seed=1)]
    shuffled = pts[rng.permutation(len(pts))]
    b = shuffled[reduce_points(shuffled, 0.15, seed=1, chunk=50)]
    np.testing.assert_array_equal(sorted_rows(a), sorted_rows(b))


def test_reduce_collapses_exact_duplicates():
    base = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    kept = reduce_points(np.vstack([base, base, base]), 0.2)
    assert len(kept) == 3


# --- mask, plane, search box ------------------------------------------------------------


def test_mask_voxels_use_matlab_rounding_and_xyz_order(tmp_path):
    mask = np.zeros((10, 10, 10), dtype=bool)
    mask[:, :, :] = True
    mask[2, 5, 7] = False  # one hole, at an asymmetric index to pin the axis order
    write_mask(tmp_path / "ObsMask1_10.mat", mask, [[0, 0, 0], [9, 9, 9]], 1.0)
    obs = load_obs_mask(tmp_path / "ObsMask1_10.mat")
    assert obs.mask.shape == (10, 10, 10) and obs.res == 1.0
    pts = np.array([
        [2.0, 5.0, 7.0],  # the hole
        [7.0, 5.0, 2.0],  # same indices, other order: observed
        [-0.5, 0.0, 0.0],  # Qv = 0.5 -> Matlab round 1 -> first voxel: inside
        [-0.6, 0.0, 0.0],  # Qv = 0.4 -> 0: outside
        [9.4, 0.0, 0.0],  # Qv = 10.4 -> 10: last voxel
        [8.5, 0.0, 0.0],  # Qv = 9.5 -> 10 (half away from zero; half-to-even would give 10 too)
        [9.5, 0.0, 0.0],  # Qv = 10.5 -> 11 in Matlab (half-to-even rounding would give 10): outside
        [2.4, 5.4, 7.4],  # rounds into the hole
        [2.5, 5.0, 7.0],  # Qv = 3.5 -> 4: next voxel, observed
    ])
    np.testing.assert_array_equal(in_obs_mask(pts, obs), [False, True, True, False, True, True, False, False, True])


def test_mask_bb_offset_and_resolution():
    mask = np.zeros((4, 4, 4), dtype=bool)
    mask[1, 2, 3] = True
    obs = ObsMask(mask=mask, bb=np.array([[10.0, 20.0, 30.0], [14.0, 24.0, 34.0]]), res=0.5)
    # voxel (1,2,3) is centred at BB[0] + index * Res = (10.5, 21, 31.5)
    pts = np.array([[10.5, 21.0, 31.5], [10.7, 21.2, 31.7], [10.0, 21.0, 31.5], [11.0, 21.0, 31.5]])
    np.testing.assert_array_equal(in_obs_mask(pts, obs), [True, True, False, False])


def test_plane_file_and_side(tmp_path):
    scipy.io.savemat(tmp_path / "Plane1.mat", {"P": np.array([[0.0], [0.0], [1.0], [-2.0]])})
    plane = load_plane(tmp_path / "Plane1.mat")
    np.testing.assert_array_equal(plane, [0, 0, 1, -2])
    pts = np.array([[0.0, 0.0, 3.0], [5.0, 5.0, 2.0], [0.0, 0.0, 1.0]])
    np.testing.assert_array_equal(above_plane(pts, plane), [True, False, False])  # strictly above


def test_search_box_tiles_past_bb():
    bb = np.array([[0.0, 0.0, 0.0], [130.0, 10.0, 10.0]])
    # x: floor(130 / 60) + 1 = 3 cells -> [0, 180); y, z: 1 cell -> [0, 60)
    pts = np.array([[170.0, 59.0, 0.0], [180.0, 0.0, 0.0], [-1e-9, 0.0, 0.0], [0.0, 0.0, 60.0]])
    np.testing.assert_array_equal(in_search_box(pts, bb), [True, False, False, False])


# --- the whole evaluation ---------------------------------------------------------------


def scan_fixture(tmp_path):
    """A small scan: 125 STL points above the plane on a 2 mm grid, 125 below it."""
    axis = np.arange(0.0, 10.0, 2.0)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    mask = np.zeros((61, 61, 61), dtype=bool)
    mask[:41] = True  # x up to ~20 mm observed, beyond it not
    write_mask(tmp_path / "ObsMask1_10.mat", mask, [[-20, -20, -20], [40, 40, 40]], 1.0)
    scipy.io.savemat(tmp_path / "Plane1.mat", {"P": np.array([[0.0], [0.0], [1.0], [1.0]])})  # z > -1
    return grid, load_obs_mask(tmp_path / "ObsMask1_10.mat"), load_plane(tmp_path / "Plane1.mat")


def test_dtu_hand_checked_scan(tmp_path):
    grid, obs, plane = scan_fixture(tmp_path)
    below = grid - [0.0, 0.0, 10.0]  # STL points under the plane: not used for completeness
    far_stl = np.array([[30.0, 0.0, 0.5]])  # above the plane, in the unobserved region
    stl = np.vstack([grid, below, far_stl])
    shifted = grid + [0.25, 0.0, 0.0]
    pred = np.vstack([
        shifted,
        shifted[:10],  # exact duplicates: thinning keeps one of each
        [[30.0, 0.0, 0.0]],  # outside the mask: no accuracy, but still near far_stl
        [[0.0, 0.0, 35.0]],  # inside the mask, 27 mm from the STL: an outlier
    ])
    m = dtu_metrics(pred, stl, obs, plane, tau=0.3)
    assert m["points"] == {"pred": 126, "gt": 126}  # 125 + outlier in mask; 125 + far_stl above
    assert m["accuracy"] == pytest.approx(0.25)  # outlier (>= 20 mm) dropped from the mean
    # far_stl's nearest prediction is the unmasked point 0.5 mm away: completeness measures
    # to the whole thinned prediction, not only its masked part.
    assert m["completeness"] == pytest.approx((125 * 0.25 + 0.5) / 126)
    assert m["overall"] == pytest.approx((m["accuracy"] + m["completeness"]) / 2)
    assert m["precision"] == pytest.approx(125 / 126)  # the dropped outlier counts as a miss
    assert m["recall"] == pytest.approx(125 / 126)


def test_dtu_matches_direct_scipy_computation(tmp_path):
    grid, obs, plane = scan_fixture(tmp_path)
    rng = np.random.default_rng(8)
    stl = rng.uniform(-5, 15, (600, 3))
    pred = rng.uniform(-25, 30, (900, 3))
    m = dtu_metrics(pred, stl, obs, plane, tau=1.5, seed=2)
    # Oracle: the official steps spelled out with brute-force distances.
    red = pred[sequential_reduce(pred, 0.2, visiting_order(pred, 2))]
    in_mask = in_obs_mask(red, obs)
    d_data = np.linalg.norm(red[in_mask][:, None] - stl[None], axis=2).min(axis=1)
    d_data[~in_search_box(red[in_mask], obs.bb)] = 60.0
    used = stl[stl @ plane[:3] + plane[3] > 0]
    d_stl = np.linalg.norm(used[:, None] - red[None], axis=2).min(axis=1)
    d_stl[~in_search_box(used, obs.bb)] = 60.0
    assert m["points"] == {"pred": int(in_mask.sum()), "gt": len(used)}
    assert m["accuracy"] == pytest.approx(d_data[d_data < 20].mean(), rel=1e-12)
    assert m["completeness"] == pytest.approx(d_stl[d_stl < 20].mean(), rel=1e-12)
    assert m["precision"] == pytest.approx((d_data < 1.5).mean())
    assert m["recall"] == pytest.approx((d_stl < 1.5).mean())
    # Some predicted points are outside the box, outside the mask and far: all branches ran.
    assert (~in_mask).any() and (d_data >= 20).any() and (~in_search_box(red, obs.bb)).any()


def test_dtu_stable_under_point_order(tmp_path):
    grid, obs, plane = scan_fixture(tmp_path)
    rng = np.random.default_rng(9)
    stl = rng.uniform(0, 10, (500, 3))
    pred = stl + rng.normal(scale=0.3, size=stl.shape)
    pred = np.vstack([pred, pred + rng.normal(scale=0.05, size=pred.shape)])  # dense pairs to thin
    a = dtu_metrics(pred, stl, obs, plane)
    b = dtu_metrics(pred[rng.permutation(len(pred))], stl[rng.permutation(len(stl))], obs, plane)
    assert a == b


def test_dtu_points_outside_the_search_box_are_outliers(tmp_path):
    grid, obs, plane = scan_fixture(tmp_path)
    # Just below BB[0] in x: Matlab rounding still puts it in voxel 1 (inside the mask),
    # but MaxDistCP never searches it, so it gets 60 mm and is dropped.
    edge_pred = np.array([[-20.4, 0.0, 0.0]])
    stl = np.vstack([grid, [[-20.3, 0.0, 0.0]]])
    pred = np.vstack([grid, edge_pred])
    assert in_obs_mask(edge_pred, obs)[0] and not in_search_box(edge_pred, obs.bb)[0]
    m = dtu_metrics(pred, stl, obs, plane, tau=0.5)
    assert m["points"]["pred"] == 126
    assert m["accuracy"] == 0.0  # only the 125 exact matches are averaged
    assert m["precision"] == pytest.approx(125 / 126)


def test_dtu_empty_after_masking(tmp_path):
    grid, obs, plane = scan_fixture(tmp_path)
    with pytest.raises(EmptyCloudError, match="observation mask") as info:
        dtu_metrics(grid + [30.0, 0.0, 0.0], grid, obs, plane)  # all in the unobserved part
    assert info.value.which == "pred"
    with pytest.raises(EmptyCloudError, match="above the plane") as info:
        dtu_metrics(grid, grid - [0.0, 0.0, 20.0], obs, plane)
    assert info.value.which == "gt"


def test_mat_file_errors(tmp_path):
    scipy.io.savemat(tmp_path / "wrong.mat", {"ObsMask": np.ones((2, 2, 2))})
    with pytest.raises(InputError, match="no variable BB, Res") as info:
        load_obs_mask(tmp_path / "wrong.mat")
    assert info.value.path == str(tmp_path / "wrong.mat")
    (tmp_path / "junk.mat").write_bytes(b"this is not a MATLAB file at all, just text" * 4)
    with pytest.raises(InputError, match="cannot read MATLAB file"):
        load_plane(tmp_path / "junk.mat")
    with pytest.raises(InputError, match="no such file"):
        load_plane(tmp_path / "missing.mat")
    scipy.io.savemat(tmp_path / "P3.mat", {"P": np.ones(3)})
    with pytest.raises(InputError, match="4 finite numbers"):
        load_plane(tmp_path / "P3.mat")
    write_mask(tmp_path / "flat.mat", np.ones((3, 3)), [[0, 0, 0], [1, 1, 1]], 1.0)
    with pytest.raises(InputError, match="3-D"):
        load_obs_mask(tmp_path / "flat.mat")
