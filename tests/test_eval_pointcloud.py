"""Generic point-cloud metrics against hand-checked cases and a brute-force SciPy oracle."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.distance import cdist

from pvamvs.evaluation import METRIC_KEYS, EmptyCloudError, cloud_metrics, distance_metrics
from pvamvs.evaluation.pointcloud import QUERY_CHUNK, nearest_distances, order_free_mean


def brute_force(pred, gt, tau, max_dist):
    """The contract's definitions computed directly from the full distance matrix."""
    d = cdist(pred, gt)
    acc_d, comp_d = d.min(axis=1), d.min(axis=0)
    acc = np.minimum(acc_d, max_dist).mean()
    comp = np.minimum(comp_d, max_dist).mean()
    p = (acc_d < tau).mean()
    r = (comp_d < tau).mean()
    f = 2 * p * r / (p + r) if p + r > 0 else 0.0
    return {"accuracy": acc, "completeness": comp, "overall": (acc + comp) / 2, "precision": p, "recall": r, "fscore": f}


def grid(n=6, spacing=1.0):
    axis = np.arange(n, dtype=np.float64) * spacing
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)


def test_identical_clouds_are_perfect():
    pts = np.random.default_rng(0).normal(size=(500, 3))
    m = cloud_metrics(pts, pts.copy(), tau=1e-3, max_dist=20.0)
    assert set(m) == set(METRIC_KEYS)
    assert m["points"] == {"pred": 500, "gt": 500}
    assert m["accuracy"] == m["completeness"] == m["overall"] == 0.0
    assert m["precision"] == m["recall"] == m["fscore"] == 1.0


def test_shifted_copy_reports_the_shift():
    # Grid spacing 1 and a shift of 0.125 (exact in binary): each point's nearest
    # neighbour is its own shifted twin, at exactly 0.125.
    gt = grid()
    pred = gt + np.array([0.0, 0.125, 0.0])
    m = cloud_metrics(pred, gt, tau=0.2, max_dist=20.0)
    assert m["accuracy"] == m["completeness"] == m["overall"] == 0.125
    assert m["fscore"] == 1.0
    # The same shift is a miss at a threshold just below it ("within" is strict).
    m = cloud_metrics(pred, gt, tau=0.125, max_dist=20.0)
    assert m["precision"] == m["recall"] == m["fscore"] == 0.0


def test_max_dist_caps_outliers_and_counts_them_as_misses():
    gt = grid(3)
    outlier = np.array([[100.0, 0.0, 0.0]])
    pred = np.vstack([gt, outlier])  # one far point, 99 from the nearest GT point
    m = cloud_metrics(pred, gt, tau=0.5, max_dist=10.0)
    assert m["accuracy"] == pytest.approx(10.0 / len(pred))  # capped at 10, not 99
    assert m["completeness"] == 0.0
    assert m["precision"] == pytest.approx(27 / 28)
    assert m["recall"] == 1.0
    assert m["fscore"] == pytest.approx(2 * (27 / 28) / (1 + 27 / 28))


def test_half_recall_hand_checked():
    # GT has a second, far-away half the prediction never reached.
    near = grid(3)
    gt = np.vstack([near, near + 50.0])
    m = cloud_metrics(near, gt, tau=0.1, max_dist=5.0)
    assert m["precision"] == 1.0 and m["recall"] == 0.5
    assert m["fscore"] == pytest.approx(2 / 3)
    assert m["completeness"] == pytest.approx(2.5)  # half the GT at distance >= 5, capped


@settings(max_examples=40, deadline=None)
@given(
    pred=arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=st.floats(-10, 10)),
    gt=arrays(np.float64, st.tuples(st.integers(1, 40), st.just(3)), elements=st.floats(-10, 10)),
    tau=st.floats(0.01, 5.0),
    max_dist=st.floats(0.1, 30.0),
)
def test_matches_brute_force(pred, gt, tau, max_dist):
    m = cloud_metrics(pred, gt, tau, max_dist)
    want = brute_force(pred, gt, tau, max_dist)
    for key, value in want.items():
        assert m[key] == pytest.approx(value, rel=1e-12, abs=1e-12), key


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_bit_identical_under_point_order(seed):
    rng = np.random.default_rng(seed)
    pred = rng.normal(size=(300, 3))
    gt = rng.normal(size=(200, 3)) * 1.5
    a = cloud_metrics(pred, gt, 0.3, 2.0)
    b = cloud_metrics(pred[rng.permutation(300)], gt[rng.permutation(200)], 0.3, 2.0)
    assert a == b  # exact equality: the means sum in sorted order


def test_nearest_distances_across_query_chunks():
    # More query points than one chunk, so the chunk seams are exercised.
    rng = np.random.default_rng(1)
    ref = rng.random((50, 3))
    query = rng.random((QUERY_CHUNK + 17, 3))
    got = nearest_distances(query, ref)
    sample = rng.choice(len(query), 500, replace=False)
    np.testing.assert_allclose(got[sample], cdist(query[sample], ref).min(axis=1), rtol=1e-12)
    seen = []
    nearest_distances(query, ref, progress=lambda label, done, total: seen.append((label, done, total)))
    assert seen == [("distances", QUERY_CHUNK, len(query)), ("distances", len(query), len(query))]


def test_order_free_mean():
    values = np.random.default_rng(2).random(1000) * 1e6
    assert order_free_mean(values) == order_free_mean(values[::-1])
    assert order_free_mean(values) == pytest.approx(values.mean(), rel=1e-12)
    assert np.isnan(order_free_mean(np.array([])))


def test_drop_rule_excludes_outliers_from_means_only():
    m = distance_metrics(np.array([1.0, 3.0, 25.0]), np.array([20.0, 2.0]), tau=2.5, max_dist=20.0, beyond="drop")
    assert m["accuracy"] == 2.0  # 25 dropped
    assert m["completeness"] == 2.0  # 20 dropped: only distances < 20 are kept
    assert m["precision"] == pytest.approx(1 / 3)  # the dropped point still counts as a miss
    assert m["recall"] == 0.5


@pytest.mark.parametrize(
    "pred, gt, which",
    [(np.zeros((0, 3)), np.ones((3, 3)), "pred"), (np.ones((3, 3)), np.zeros((0, 3)), "gt")],
)
def test_empty_cloud_names_the_side(pred, gt, which):
    with pytest.raises(EmptyCloudError) as info:
        cloud_metrics(pred, gt, 1.0, 20.0)
    assert info.value.which == which


def test_rejects_bad_arrays_and_thresholds():
    good = np.zeros((4, 3))
    with pytest.raises(ValueError, match=r"\[N,3\]"):
        cloud_metrics(np.zeros((4, 2)), good, 1.0, 20.0)
    with pytest.raises(ValueError, match="non-finite"):
        cloud_metrics(np.array([[0.0, np.nan, 0.0]]), good, 1.0, 20.0)
    with pytest.raises(ValueError, match="tau"):
        cloud_metrics(good, good, 0.0, 20.0)
    with pytest.raises(ValueError, match="max_dist"):
        cloud_metrics(good, good, 1.0, -1.0)
