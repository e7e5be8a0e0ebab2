"""Tanks and Temples precision / recall / F-score, as the official Open3D toolbox computes them.

The toolbox's ``EvaluateHisto`` transforms the reconstruction by the alignment, crops both
clouds with the scene's ``SelectionPolygonVolume`` JSON, voxel-down-samples both at
``tau / 2``, and counts nearest-neighbour distances ``< tau`` in both directions. This module
does the same with NumPy/SciPy. The toolbox's ICP refinement of the alignment (which needs
the camera trajectory) is not done: the given 4x4 matrix is used as the final alignment.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.spatial import cKDTree

from pvamvs.core.errors import InputError
from pvamvs.evaluation.pointcloud import EmptyCloudError, as_points, canonical_order, distance_metrics, nearest_distances
from pvamvs.evaluation.progress import ProgressFn

# Per-scene tau (metres) of the toolbox's ``scenes_tau_dict``: the training scenes, the only
# ones with public ground truth.
TANKS_TAU = {
    "Barn": 0.01,
    "Caterpillar": 0.005,
    "Church": 0.025,
    "Courthouse": 0.025,
    "Ignatius": 0.003,
    "Meetingroom": 0.01,
    "Truck": 0.005,
}

_AXES = {"X": (1, 2, 0), "Y": (0, 2, 1), "Z": (0, 1, 2)}  # (u, v, w) as in Open3D's CropInPolygon


@dataclass(frozen=True)
class CropVolume:
    """Open3D's ``SelectionPolygonVolume``: a polygon extruded along one axis."""

    polygon: np.ndarray  # float64 [K, 3]
    orthogonal_axis: str  # "X", "Y" or "Z"
    axis_min: float
    axis_max: float

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean [N], point for point what Open3D's ``CropInPolygon`` keeps.

        The axis range is inclusive; in the plane, a point is inside when an odd number of
        the polygon's edge crossings on its scan line lie strictly below its coordinate
        (Open3D's sorted-nodes / lower_bound test), with the same half-open edge rule
        and the same arithmetic for the crossing.
        """
        points = np.asarray(points, dtype=np.float64)
        u, v, w = _AXES[self.orthogonal_axis]
        pu, pv, pw = points[:, u], points[:, v], points[:, w]
        in_range = (pw >= self.axis_min) & (pw <= self.axis_max)
        below = np.zeros(len(points), dtype=np.int64)
        poly = self.polygon
        k = len(poly)
        with np.errstate(divide="ignore", invalid="ignore"):
            for i in range(k):
                j = (i + 1) % k
                ui, vi, uj, vj = poly[i, u], poly[i, v], poly[j, u], poly[j, v]
                crosses = ((vi < pv) & (vj >= pv)) | ((vj < pv) & (vi >= pv))
                node = ui + (pv - vi) / (vj - vi) * (uj - ui)
                below += crosses & (node < pu)
        return in_range & (below % 2 == 1)


def crop_from_json(data: dict, path: str | None = None) -> CropVolume:
    def bad(msg: str) -> InputError:
        return InputError(path, f"not a crop volume: {msg}")

    if not isinstance(data, dict):
        raise bad("expected a JSON object")
    cls = data.get("class_name", "SelectionPolygonVolume")
    if cls != "SelectionPolygonVolume":
        raise bad(f"class_name is {cls!r}, expected 'SelectionPolygonVolume'")
    for key in ("bounding_polygon", "orthogonal_axis", "axis_min", "axis_max"):
        if key not in data:
            raise bad(f"no {key!r}")
    try:
        polygon = np.asarray(data["bounding_polygon"], dtype=np.float64)
        axis_min, axis_max = float(data["axis_min"]), float(data["axis_max"])
    except (TypeError, ValueError):
        raise bad("bounding_polygon, axis_min and axis_max must be numbers") from None
    if polygon.ndim != 2 or polygon.shape[1] != 3 or len(polygon) < 3 or not np.isfinite(polygon).all():
        raise bad(f"bounding_polygon must be 3 or more [x, y, z] points, got shape {polygon.shape}")
    axis = str(data["orthogonal_axis"]).upper()
    if axis not in _AXES:
        raise bad(f"orthogonal_axis is {data['orthogonal_axis']!r}, expected X, Y or Z")
    return CropVolume(polygon=polygon, orthogonal_axis=axis, axis_min=axis_min, axis_max=axis_max)


def load_crop(path: str | os.PathLike) -> CropVolume:
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except OSError as e:
        raise InputError(path, f"cannot read crop file ({e.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(path, f"not valid JSON ({e})") from None
    return crop_from_json(data, path)


def load_alignment(path: str | os.PathLike) -> np.ndarray:
    """A 4x4 matrix from a whitespace-separated text file (the toolbox's ``*_trans.txt``)."""
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError as e:
        raise InputError(path, f"cannot read alignment file ({e.strerror})") from None
    try:
        values = np.array([float(x) for x in text.split()], dtype=np.float64)
    except ValueError:
        raise InputError(path, "alignment file holds something that is not a number") from None
    if values.size != 16 or not np.isfinite(values).all():
        raise InputError(path, f"expected a 4x4 matrix (16 finite numbers), found {values.size} numbers")
    return values.reshape(4, 4)


def apply_transform(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """``matrix @ [p; 1]`` with the homogeneous divide, as Open3D's ``transform``."""
    points = np.asarray(points, dtype=np.float64)
    matrix = np.asarray(matrix, dtype=np.float64)
    if matrix.shape != (4, 4):
        raise ValueError(f"transform must be 4x4, got shape {matrix.shape}")
    h = points @ matrix[:3, :3].T + matrix[:3, 3]
    wgt = points @ matrix[3, :3] + matrix[3, 3]
    if np.any(wgt == 0):
        raise ValueError("transform sends points to infinity (homogeneous w = 0)")
    return h / wgt[:, None]


def voxel_downsample(points: np.ndarray, voxel: float) -> np.ndarray:
    """Centroid of the points in each occupied voxel, as Open3D's ``voxel_down_sample``.

    The grid starts half a voxel below the cloud's minimum corner. Points are summed in
    coordinate order, so the centroids do not depend on the input order. Output rows are
    sorted by voxel.
    """
    points = np.asarray(points, dtype=np.float64)
    if not (voxel > 0):
        raise ValueError(f"voxel size must be positive, got {voxel}")
    if len(points) == 0:
        return points.reshape(0, 3)
    points = points[canonical_order(points)]
    origin = points.min(axis=0) - voxel * 0.5
    index = np.floor((points - origin) / voxel).astype(np.int64)
    dims = index.max(axis=0) + 1
    if float(dims[0]) * float(dims[1]) * float(dims[2]) < 2.0**62:
        # One int64 per voxel: a 1-D unique is several times faster than unique rows.
        key = (index[:, 0] * dims[1] + index[:, 1]) * dims[2] + index[:, 2]
        _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(index, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    sums = np.stack([np.bincount(inverse, weights=points[:, c], minlength=len(counts)) for c in range(3)], axis=1)
    return sums / counts[:, None]


def tanks_metrics(
    pred: np.ndarray,
    gt: np.ndarray,
    tau: float,
    *,
    crop: Optional[CropVolume] = None,
    transform: Optional[np.ndarray] = None,
    max_dist: float = np.inf,
    workers: int = 1,
    progress: Optional[ProgressFn] = None,
    thresholds: Optional[Sequence[float]] = None,
) -> dict:
    """Tanks-and-Temples precision / recall / F-score at ``tau`` (and capped mean distances).

    ``transform`` (4x4) is applied to ``pred`` only; ``crop`` to both; both are then voxel
    down-sampled at ``tau / 2``. ``points`` counts the down-sampled clouds. Accuracy and
    completeness (not reported by the toolbox) are the means of ``min(d, max_dist)``.
    """
    pred = as_points(pred, "pred")
    gt = as_points(gt, "gt")
    if not (np.isfinite(tau) and tau > 0):
        raise ValueError(f"tau must be a positive number, got {tau}")
    if transform is not None:
        pred = apply_transform(pred, transform)
    if crop is not None:
        pred = pred[crop.contains(pred)]
        gt = gt[crop.contains(gt)]
        if len(pred) == 0:
            raise EmptyCloudError("pred", "no predicted point lies inside the crop volume (is the alignment right?)")
        if len(gt) == 0:
            raise EmptyCloudError("gt", "no ground-truth point lies inside the crop volume")
    pred = voxel_downsample(pred, tau / 2.0)
    gt = voxel_downsample(gt, tau / 2.0)
    d_pred = nearest_distances(pred, cKDTree(gt), workers=workers, progress=progress, label="precision")
    d_gt = nearest_distances(gt, cKDTree(pred), workers=workers, progress=progress, label="recall")
    return distance_metrics(d_pred, d_gt, tau, max_dist, beyond="cap", thresholds=thresholds)


def scene_tau(name: str) -> Optional[float]:
    """The official tau of a training scene, matched case-insensitively; ``None`` if unknown."""
    for scene, tau in TANKS_TAU.items():
        if scene.lower() == name.lower():
            return tau
    return None
