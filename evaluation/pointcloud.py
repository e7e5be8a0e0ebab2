"""Point-cloud accuracy, completeness, precision, recall and F-score with SciPy KD-trees.

Definitions (``d(p, Q)`` = Euclidean distance from ``p`` to its nearest point of ``Q``):

* accuracy     = mean over predicted points of ``min(d(p, GT), max_dist)``
* completeness = mean over GT points of ``min(d(g, pred), max_dist)``
* overall      = (accuracy + completeness) / 2
* precision    = fraction of predicted points with ``d(p, GT) < tau``
* recall       = fraction of GT points with ``d(g, pred) < tau``
* fscore       = 2 P R / (P + R), 0 when both are 0

"Within tau" is strict (``<``), as in the Tanks and Temples toolbox, so every mode of
``pva-eval`` counts a point the same way.
"""
from __future__ import annotations

from typing import Literal, Optional, Sequence

import numpy as np
from scipy.spatial import cKDTree

from pvamvs.evaluation.progress import ProgressFn, report

# Keys of every point-cloud result, in the order the command line prints them.
METRIC_KEYS = ("points", "accuracy", "completeness", "overall", "precision", "recall", "fscore")

# Query points per KD-tree call: small enough that progress moves on big clouds, large
# enough that the per-call overhead is invisible.
QUERY_CHUNK = 1 << 18


class EmptyCloudError(ValueError):
    """A cloud that has (or is left with) no points; ``which`` is ``"pred"`` or ``"gt"``.

    The command line uses ``which`` to name the offending file in its one-line error.
    """

    def __init__(self, which: str, message: str):
        self.which = which
        super().__init__(message)


def as_points(points: np.ndarray, which: str = "pred") -> np.ndarray:
    """``points`` as a C-contiguous float64 [N,3] array; rejects other shapes, NaN/inf and N = 0."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{which} points must be an [N,3] array, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise EmptyCloudError(which, f"the {which} cloud has no points")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise ValueError(f"the {which} cloud has {int(bad.sum())} non-finite points")
    return np.ascontiguousarray(arr)


def nearest_distances(
    query: np.ndarray,
    reference: np.ndarray | cKDTree,
    *,
    workers: int = 1,
    progress: Optional[ProgressFn] = None,
    label: str = "distances",
) -> np.ndarray:
    """Distance from each ``query`` point to its nearest ``reference`` point (float64 [N]).

    ``reference`` may be a prebuilt ``cKDTree`` so one tree serves several queries.
    The nearest distance is a minimum over exact pairwise distances, so it does not depend
    on the order of either cloud.
    """
    tree = reference if isinstance(reference, cKDTree) else cKDTree(as_points(reference, "reference"))
    query = np.asarray(query, dtype=np.float64)
    n = len(query)
    out = np.empty(n, dtype=np.float64)
    for start in range(0, n, QUERY_CHUNK):
        stop = min(start + QUERY_CHUNK, n)
        out[start:stop], _ = tree.query(query[start:stop], k=1, workers=workers)
        report(progress, label, stop, n)
    return out


def order_free_mean(values: np.ndarray) -> float:
    """Mean that is bit-identical for any permutation of ``values`` (NaN when empty).

    Summing in sorted order fixes the rounding, so a shuffled cloud gives exactly the same
    metrics rather than ones that differ in the last digit.
    """
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return float("nan")
    return float(np.sort(values).sum() / values.size)


def fscore(precision: float, recall: float) -> float:
    total = precision + recall
    return float(2.0 * precision * recall / total) if total > 0 else 0.0


def distance_metrics(
    pred_to_gt: np.ndarray,
    gt_to_pred: np.ndarray,
    tau: float,
    max_dist: float,
    *,
    beyond: Literal["cap", "drop"] = "cap",
    points: Optional[dict] = None,
    thresholds: Optional[Sequence[float]] = None,
) -> dict:
    """Metrics from precomputed nearest-neighbour distances.

    ``beyond="cap"`` averages ``min(d, max_dist)``; ``beyond="drop"`` averages only the
    distances ``< max_dist`` (the DTU script's outlier rule). Precision and recall always
    count over every distance given. ``points`` overrides the reported point counts.
    ``thresholds`` adds ``"curve"``: :func:`threshold_curve` at those distances.
    """
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number, got {tau}")
    if not (max_dist > 0):  # inf is allowed: no cap at all
        raise ValueError(f"max_dist must be positive, got {max_dist}")
    d_acc = np.asarray(pred_to_gt, dtype=np.float64)
    d_comp = np.asarray(gt_to_pred, dtype=np.float64)
    if d_acc.size == 0:
        raise EmptyCloudError("pred", "no predicted point to evaluate")
    if d_comp.size == 0:
        raise EmptyCloudError("gt", "no ground-truth point to evaluate")

    def mean(d: np.ndarray) -> float:
        if beyond == "cap":
            return order_free_mean(np.minimum(d, max_dist))
        if beyond == "drop":
            return order_free_mean(d[d < max_dist])
        raise ValueError(f"beyond must be 'cap' or 'drop', got {beyond!r}")

    accuracy = mean(d_acc)
    completeness = mean(d_comp)
    precision = float(np.count_nonzero(d_acc < tau) / d_acc.size)
    recall = float(np.count_nonzero(d_comp < tau) / d_comp.size)
    out = {
        "points": dict(points) if points is not None else {"pred": int(d_acc.size), "gt": int(d_comp.size)},
        "accuracy": accuracy,
        "completeness": completeness,
        "overall": (accuracy + completeness) / 2.0,
        "precision": precision,
        "recall": recall,
        "fscore": fscore(precision, recall),
    }
    if thresholds is not None:
        out["curve"] = threshold_curve(d_acc, d_comp, thresholds)
    return out


def curve_thresholds(tau: float, count: int = 40, upto: float = 4.0) -> np.ndarray:
    """``count`` evenly spaced distance thresholds in (0, ``upto`` * tau]; tau is one of
    them when ``count / upto`` is a whole number (the default: the 10th of 40)."""
    return np.linspace(0.0, upto * tau, count + 1)[1:]


def threshold_curve(pred_to_gt: np.ndarray, gt_to_pred: np.ndarray, thresholds: Sequence[float]) -> dict:
    """Precision, recall and F-score at each threshold (strict ``<``, as at tau):
    ``{"threshold": [...], "precision": [...], "recall": [...], "fscore": [...]}``."""
    t = np.asarray(thresholds, dtype=np.float64)
    d_acc = np.sort(np.asarray(pred_to_gt, dtype=np.float64))
    d_comp = np.sort(np.asarray(gt_to_pred, dtype=np.float64))
    if d_acc.size == 0 or d_comp.size == 0:
        raise EmptyCloudError("pred" if d_acc.size == 0 else "gt", "no point to evaluate")
    precision = np.searchsorted(d_acc, t, side="left") / d_acc.size
    recall = np.searchsorted(d_comp, t, side="left") / d_comp.size
    return {
        "threshold": t.tolist(),
        "precision": precision.tolist(),
        "recall": recall.tolist(),
        "fscore": [fscore(p, r) for p, r in zip(precision.tolist(), recall.tolist())],
    }


def cloud_metrics(
    pred: np.ndarray,
    gt: np.ndarray,
    tau: float,
    max_dist: float,
    *,
    workers: int = 1,
    progress: Optional[ProgressFn] = None,
    thresholds: Optional[Sequence[float]] = None,
) -> dict:
    """Accuracy / completeness / overall / precision / recall / F-score of ``pred`` against ``gt``.

    Both are [N,3] arrays in the same units as ``tau`` and ``max_dist``. Returns a dict with
    the keys of :data:`METRIC_KEYS`; ``points`` is ``{"pred": N_pred, "gt": N_gt}``;
    ``thresholds``: also ``"curve"`` (see :func:`distance_metrics`).
    """
    pred = as_points(pred, "pred")
    gt = as_points(gt, "gt")
    d_acc = nearest_distances(pred, cKDTree(gt), workers=workers, progress=progress, label="accuracy")
    d_comp = nearest_distances(gt, cKDTree(pred), workers=workers, progress=progress, label="completeness")
    return distance_metrics(d_acc, d_comp, tau, max_dist, beyond="cap", thresholds=thresholds)


def canonical_order(points: np.ndarray) -> np.ndarray:
    """Indices sorting ``points`` lexicographically by (x, y, z).

    Steps that depend on the order of the points (seeded random visiting, sums) run in
    this order, which makes their result a function of the point *set* alone.
    """
    points = np.asarray(points)
    return np.lexsort((points[:, 2], points[:, 1], points[:, 0]))

