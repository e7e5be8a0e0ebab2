"""Depth-map error against ground truth: per view and pooled over views.

A ground-truth pixel is valid when it is finite and > 0 (0 marks "no depth" in DTU-style
maps). Over the valid pixels of a view:

* ``pixels``       valid ground-truth pixels
* ``missing``      of those, pixels whose prediction is not finite (no estimate)
* ``mae``          mean |pred - gt| over valid pixels with a finite prediction
* ``rel``          mean |pred - gt| / gt over the same pixels
* ``within_1pct``  fraction of valid pixels with |pred - gt| / gt < 0.01
* ``within_2pct``  the same at 0.02
* ``within_tau``   fraction of valid pixels with |pred - gt| < tau

The ``within_*`` fractions count over all valid pixels, so a missing estimate counts as a
miss instead of silently shrinking the denominator.
"""
from __future__ import annotations

import os
from typing import Iterable, Mapping

import numpy as np

from pvamvs.core.errors import InputError

DEPTH_KEYS = ("pixels", "missing", "mae", "rel", "within_1pct", "within_2pct", "within_tau")
DEPTH_SUFFIXES = (".pfm", ".npy")


def depth_map_errors(pred: np.ndarray, gt: np.ndarray, tau: float) -> dict:
    """Errors of one predicted depth map against its ground truth (both [H,W], same shape).

    Returns a dict with the keys of :data:`DEPTH_KEYS`; means and fractions are NaN when
    the view has no pixel to average over.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if pred.shape != gt.shape:
        raise ValueError(f"depth map shape {pred.shape} differs from ground truth {gt.shape}")
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number, got {tau}")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(gt) & (gt > 0)
    g = gt[valid]
    p = pred[valid]
    estimated = np.isfinite(p)
    err = np.abs(p[estimated] - g[estimated])
    rel = err / g[estimated]
    n = int(g.size)
    nan = float("nan")
    return {
        "pixels": n,
        "missing": int(n - estimated.sum()),
        "mae": float(err.mean()) if err.size else nan,
        "rel": float(rel.mean()) if rel.size else nan,
        "within_1pct": float(np.count_nonzero(rel < 0.01) / n) if n else nan,
        "within_2pct": float(np.count_nonzero(rel < 0.02) / n) if n else nan,
        "within_tau": float(np.count_nonzero(err < tau) / n) if n else nan,
    }


def combine_depth_errors(per_view: Iterable[Mapping]) -> dict:
    """Pool per-view results as if all their pixels were one map (pixel-weighted means)."""
    views = list(per_view)
    pixels = sum(int(v["pixels"]) for v in views)
    missing = sum(int(v["missing"]) for v in views)
    estimated = pixels - missing
    nan = float("nan")

    def weighted(key: str, weight_key: str) -> float:
        total = 0.0
        weight = 0
        for v in views:
            w = int(v["pixels"]) - int(v["missing"]) if weight_key == "estimated" else int(v["pixels"])
            if w:
                total += float(v[key]) * w
                weight += w
        return total / weight if weight else nan

    return {
        "pixels": pixels,
        "missing": missing,
        "mae": weighted("mae", "estimated") if estimated else nan,
        "rel": weighted("rel", "estimated") if estimated else nan,
        "within_1pct": weighted("within_1pct", "pixels"),
        "within_2pct": weighted("within_2pct", "pixels"),
        "within_tau": weighted("within_tau", "pixels"),
    }


def _depth_files(folder: str) -> dict[str, str]:
    """Depth-map files of ``folder`` by stem; two files with one stem are ambiguous."""
    try:
        names = sorted(os.listdir(folder))
    except FileNotFoundError:
        raise InputError(folder, "no such folder") from None
    except NotADirectoryError:
        raise InputError(folder, "not a folder") from None
    except OSError as e:
        raise InputError(folder, f"cannot list folder ({e.strerror})") from None
    found: dict[str, str] = {}
    for name in names:
        stem, ext = os.path.splitext(name)
        if ext.lower() not in DEPTH_SUFFIXES or not os.path.isfile(os.path.join(folder, name)):
            continue
        if stem in found:
            raise InputError(folder, f"both {os.path.basename(found[stem])} and {name} exist; keep one")
        found[stem] = os.path.join(folder, name)
    return found


def depth_folder_errors(
    pred_dir: str | os.PathLike,
    gt_dir: str | os.PathLike,
    tau: float,
) -> tuple[dict[str, dict], dict, list[str]]:
    """Evaluate every predicted map (``.pfm``/``.npy``) that has a ground truth of the same stem.

    Returns ``(per_view, overall, unmatched)``: results by stem in sorted order, the pooled
    result, and the predicted stems that had no ground truth.
    """
    from pvamvs.evaluation.io import load_depth_map

    pred_dir, gt_dir = os.fspath(pred_dir), os.fspath(gt_dir)
    preds = _depth_files(pred_dir)
    gts = _depth_files(gt_dir)
    if not preds:
        raise InputError(pred_dir, "no depth maps (.pfm or .npy) in this folder")
    common = sorted(set(preds) & set(gts))
    if not common:
        raise InputError(gt_dir, f"no ground-truth file matches a name in {pred_dir} (e.g. {min(preds)})")
    per_view: dict[str, dict] = {}
    for stem in common:
        pred = load_depth_map(preds[stem])
        gt = load_depth_map(gts[stem])
        if pred.shape != gt.shape:
            raise InputError(preds[stem], f"size {pred.shape[1]}x{pred.shape[0]} differs from ground truth "
                             f"{gt.shape[1]}x{gt.shape[0]} ({gts[stem]})")
        per_view[stem] = depth_map_errors(pred, gt, tau)
    overall = combine_depth_errors(per_view.values())
    if overall["pixels"] == 0:
        raise InputError(gt_dir, "no valid ground-truth pixel (all are 0 or non-finite)")
    return per_view, overall, sorted(set(preds) - set(gts))
