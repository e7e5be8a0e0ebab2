"""Depth-map errors: validity rules, per-view values, pooling, and reading folders."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pvamvs.core.errors import InputError
from pvamvs.core.pfm import write_pfm
from pvamvs.evaluation import DEPTH_KEYS, combine_depth_errors, depth_map_errors
from pvamvs.evaluation.depthmaps import depth_folder_errors


def test_hand_checked_view():
    gt = np.array([[100.0, 200.0], [0.0, np.nan]])  # two invalid pixels: 0 and NaN
    pred = np.array([[101.5, 190.0], [5.0, 7.0]])
    r = depth_map_errors(pred, gt, tau=2.0)
    assert set(r) == set(DEPTH_KEYS)
    assert r["pixels"] == 2 and r["missing"] == 0
    assert r["mae"] == pytest.approx((1.5 + 10.0) / 2)
    assert r["rel"] == pytest.approx((0.015 + 0.05) / 2)
    assert r["within_1pct"] == 0.0  # 1.5 % and 5 %
    assert r["within_2pct"] == 0.5
    assert r["within_tau"] == 0.5  # |error| 1.5 < 2, 10 is not


def test_perfect_prediction():
    gt = np.random.default_rng(0).uniform(400, 900, (30, 40))
    r = depth_map_errors(gt.copy(), gt, tau=0.5)
    assert r["mae"] == r["rel"] == 0.0
    assert r["within_1pct"] == r["within_2pct"] == r["within_tau"] == 1.0


def test_missing_predictions_are_misses_not_skipped():
    gt = np.full((2, 2), 10.0)
    pred = np.array([[10.0, np.nan], [np.inf, 10.05]])
    r = depth_map_errors(pred, gt, tau=1.0)
    assert r["pixels"] == 4 and r["missing"] == 2
    assert r["mae"] == pytest.approx(0.025)  # over the two estimated pixels
    assert r["within_tau"] == 0.5  # over all four valid pixels


def test_no_valid_pixels_gives_nan_not_an_error():
    r = depth_map_errors(np.ones((3, 3)), np.zeros((3, 3)), tau=1.0)
    assert r["pixels"] == 0
    assert all(np.isnan(r[k]) for k in ("mae", "rel", "within_1pct", "within_2pct", "within_tau"))


def test_shape_mismatch_and_bad_tau():
    with pytest.raises(ValueError, match="shape"):
        depth_map_errors(np.ones((3, 4)), np.ones((4, 3)), 1.0)
    with pytest.raises(ValueError, match="tau"):
        depth_map_errors(np.ones((3, 3)), np.ones((3, 3)), 0.0)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), views=st.integers(1, 5))
def test_pooled_result_equals_one_big_map(seed, views):
    rng = np.random.default_rng(seed)
    preds, gts = [], []
    for _ in range(views):
        h, w = rng.integers(1, 12, 2)
        gt = rng.uniform(1, 10, (h, w))
        gt[rng.random((h, w)) < 0.3] = 0.0
        pred = gt + rng.normal(scale=0.1, size=(h, w))
        pred[rng.random((h, w)) < 0.1] = np.nan
        preds.append(pred)
        gts.append(gt)
    pooled = combine_depth_errors(depth_map_errors(p, g, 0.1) for p, g in zip(preds, gts))
    # Oracle: all pixels flattened into one map.
    one = depth_map_errors(
        np.concatenate([p.ravel() for p in preds])[None], np.concatenate([g.ravel() for g in gts])[None], 0.1
    )
    for key in DEPTH_KEYS:
        if np.isnan(one[key]):
            assert np.isnan(pooled[key]), key
        else:
            assert pooled[key] == pytest.approx(one[key], rel=1e-12, abs=1e-15), key


def test_folder_pairs_by_name_across_formats(tmp_path):
    pred_dir, gt_dir = tmp_path / "pred", tmp_path / "gt"
    pred_dir.mkdir()
    gt_dir.mkdir()
    gt_a = np.full((4, 5), 500.0, dtype=np.float32)
    gt_a[0, 0] = 0.0
    gt_b = np.linspace(400, 800, 20).reshape(4, 5)
    write_pfm(pred_dir / "00000000.pfm", gt_a + 1.0)
    np.save(gt_dir / "00000000.npy", gt_a)  # PFM prediction, .npy GT: paired by stem
    np.save(pred_dir / "00000001.npy", gt_b * 1.015)
    write_pfm(gt_dir / "00000001.pfm", gt_b.astype(np.float32))
    np.save(pred_dir / "00000002.npy", gt_b)  # no GT: reported as unmatched
    (pred_dir / "notes.txt").write_text("ignored")
    per_view, overall, unmatched = depth_folder_errors(pred_dir, gt_dir, tau=2.0)
    assert list(per_view) == ["00000000", "00000001"]
    assert unmatched == ["00000002"]
    assert per_view["00000000"]["pixels"] == 19
    assert per_view["00000000"]["mae"] == pytest.approx(1.0)
    assert per_view["00000001"]["within_1pct"] == 0.0 and per_view["00000001"]["within_2pct"] == 1.0
    assert overall["pixels"] == 39
    assert overall["within_tau"] == pytest.approx(19 / 39)  # view 1 errors are 6-12 > tau


def test_folder_errors(tmp_path):
    (tmp_path / "p").mkdir()
    (tmp_path / "g").mkdir()
    with pytest.raises(InputError, match="no depth maps"):
        depth_folder_errors(tmp_path / "p", tmp_path / "g", 1.0)
    np.save(tmp_path / "p" / "a.npy", np.ones((2, 2)))
    with pytest.raises(InputError, match="no ground-truth file matches"):
        depth_folder_errors(tmp_path / "p", tmp_path / "g", 1.0)
    np.save(tmp_path / "g" / "a.npy", np.ones((3, 2)))
    with pytest.raises(InputError, match="differs from ground truth"):
        depth_folder_errors(tmp_path / "p", tmp_path / "g", 1.0)
    np.save(tmp_path / "g" / "a.npy", np.zeros((2, 2)))
    with pytest.raises(InputError, match="no valid ground-truth pixel"):
        depth_folder_errors(tmp_path / "p", tmp_path / "g", 1.0)
    write_pfm(tmp_path / "g" / "a.pfm", np.ones((2, 2), np.float32))
    with pytest.raises(InputError, match="keep one"):
        depth_folder_errors(tmp_path / "p", tmp_path / "g", 1.0)
    with pytest.raises(InputError, match="no such folder"):
        depth_folder_errors(tmp_path / "missing", tmp_path / "g", 1.0)
