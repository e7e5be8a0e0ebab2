"""DTU MVS 2014 evaluation with the semantics of the official Matlab scripts, in NumPy/SciPy.

What the official ``BaseEvalMain_web.m`` / ``PointCompareMain.m`` / ``ComputeStat_web.m``
do, and what this module reproduces:

1. The prediction is thinned so that no two kept points are within 0.2 mm: points are
   visited in random order and each kept point removes every other point within the
   radius (``reducePts_haa``). Here the random order is seeded and applied to the points
   sorted by coordinate, so the result depends on the point set, not on its file order.
   The STL reference is used as given (it is already thinned).
2. Distances are nearest-neighbour distances, prediction -> all STL points and
   STL -> all thinned prediction points (not only the masked ones). ``MaxDistCP`` only
   searches points lying in 60 mm cells tiling the bounding box ``BB``; a point outside
   that tiled box gets 60 mm, which step 4 discards. (Inside it, distances up to 60 mm
   are exact; beyond 60 mm the cell search can differ, which only matters for a
   ``max_dist`` above 60 mm.)
3. Accuracy uses the predicted points inside the observation mask: voxel
   ``round((p - BB[0]) / Res + 1)`` (1-based, Matlab rounding) within the grid and set in
   ``ObsMask``. Completeness uses the STL points above the plane, ``P . [x y z 1] > 0``.
4. Distances of 20 mm or more are discarded as outliers (``Ddata(Ddata < MaxDist)``),
   and accuracy / completeness are the means of what remains.

Precision and recall (not part of the official script) are the fractions of the masked
prediction / above-plane STL points closer than ``tau`` (points outside the searched
box counting as 60 mm away).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
from scipy.spatial import cKDTree

from pvamvs.core.errors import InputError
from pvamvs.evaluation.pointcloud import EmptyCloudError, as_points, canonical_order, distance_metrics, nearest_distances
from pvamvs.evaluation.progress import ProgressFn, report

# Official constants (millimetres).
DOWNSAMPLE_MM = 0.2  # reducePts_haa radius used by BaseEvalMain_web.m
MAX_DIST_MM = 20.0  # ComputeStat_web.m outlier threshold
SEARCH_CELL_MM = 60.0  # MaxDistCP cell size (PointCompareMain.m's MaxDist)

# Points thinned per round of the reduction; bounds the memory of the neighbour pairs.
REDUCE_CHUNK = 1 << 16


@dataclass(frozen=True)
class ObsMask:
    """Contents of ``ObsMask{scan}_10.mat``: boolean voxel grid, bounding box, voxel size."""

    mask: np.ndarray  # bool [X, Y, Z], indexed (x, y, z) like the Matlab array
    bb: np.ndarray  # float64 [2, 3]: min corner, max corner
    res: float


def _loadmat(path: str) -> dict:
    import scipy.io

    try:
        return scipy.io.loadmat(path)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except NotImplementedError:
        # scipy reads MATLAB v4-v7.2 files; v7.3 is HDF5.
        raise InputError(path, "MATLAB v7.3 (HDF5) file; save it with -v7 to evaluate") from None
    except (OSError, ValueError, TypeError) as e:
        raise InputError(path, f"cannot read MATLAB file ({e})") from None


def load_obs_mask(path: str | os.PathLike) -> ObsMask:
    path = os.fspath(path)
    data = _loadmat(path)
    missing = [k for k in ("ObsMask", "BB", "Res") if k not in data]
    if missing:
        raise InputError(path, f"not a DTU observation mask: no variable {', '.join(missing)}")
    mask = np.asarray(data["ObsMask"])
    bb = np.asarray(data["BB"], dtype=np.float64)
    res = np.asarray(data["Res"], dtype=np.float64)
    if mask.ndim != 3 or mask.size == 0:
        raise InputError(path, f"ObsMask must be a 3-D array, got shape {mask.shape}")
    if bb.shape != (2, 3) or not np.isfinite(bb).all():
        raise InputError(path, f"BB must be a finite 2x3 array, got shape {bb.shape}")
    if res.size != 1 or not (np.isfinite(res).all() and float(res.ravel()[0]) > 0):
        raise InputError(path, "Res must be one positive number")
    return ObsMask(mask=mask.astype(bool), bb=bb, res=float(res.ravel()[0]))


def load_plane(path: str | os.PathLike) -> np.ndarray:
    """``P`` from ``Plane{scan}.mat``: 4 coefficients, a point is kept when ``P . [x y z 1] > 0``."""
    path = os.fspath(path)
    data = _loadmat(path)
    if "P" not in data:
        raise InputError(path, "not a DTU plane file: no variable P")
    plane = np.asarray(data["P"], dtype=np.float64).ravel()
    if plane.size != 4 or not np.isfinite(plane).all():
        raise InputError(path, f"P must hold 4 finite numbers, got {plane.size}")
    return plane


def visiting_order(points: np.ndarray, seed: int = 0) -> np.ndarray:
    """The seeded random order in which :func:`reduce_points` visits the points (indices).

    The permutation is drawn over the coordinate-sorted points, so the same coordinates are
    visited in the same order however the input was ordered.
    """
    return canonical_order(points)[np.random.default_rng(seed).permutation(len(points))]


def reduce_points(
    points: np.ndarray,
    min_dist: float = DOWNSAMPLE_MM,
    *,
    seed: int = 0,
    chunk: int = REDUCE_CHUNK,
    progress: Optional[ProgressFn] = None,
) -> np.ndarray:
    """Indices (ascending) of the points kept by DTU's ``reducePts_haa`` thinning.

    Visiting points in a seeded random order, a point is kept unless an earlier *kept*
    point lies within ``min_dist`` (inclusive, as Matlab's ``rangesearch``). The visiting
    order is drawn over the coordinate-sorted points, so any permutation of the input
    keeps the same coordinates.

    The sequential rule is evaluated a chunk of the visiting order at a time. When a point
    is kept, all its neighbours are marked removed, so a later chunk only looks at points
    no earlier kept point has removed. Inside a chunk, rounds keep every undecided point
    with no undecided earlier neighbour (exactly the points the sequential loop would keep
    next) and remove their neighbours, until all are decided. ``chunk`` only trades memory
    for speed; the result does not depend on it.
    """
    points = as_points(points, "pred")
    if not (min_dist > 0):
        raise ValueError(f"min_dist must be positive, got {min_dist}")
    n = len(points)
    visit = visiting_order(points, seed)
    tree = cKDTree(points)
    kept = np.zeros(n, dtype=bool)
    removed = np.zeros(n, dtype=bool)
    position = np.full(n, -1, dtype=np.int64)  # place in the current chunk, -1 outside it
    for start in range(0, n, chunk):
        ids = visit[start : start + chunk]
        ids = ids[~removed[ids]]  # still in visiting order
        m = len(ids)
        if m:
            pairs = cKDTree(points[ids]).sparse_distance_matrix(tree, min_dist, output_type="ndarray")
            a, other = pairs["i"], pairs["j"]
            position[ids] = np.arange(m)
            # Edges inside the chunk, as local positions (smaller = visited earlier); both
            # directions are present because every chunk point queried the whole tree.
            b = position[other]
            inside = (b >= 0) & (b != a)
            ea, eb = a[inside], b[inside]
            undecided = np.ones(m, dtype=bool)
            keep_local = np.zeros(m, dtype=bool)
            while undecided.any():
                live = undecided[ea] & undecided[eb]
                ea, eb = ea[live], eb[live]
                blocked = np.zeros(m, dtype=bool)
                blocked[ea[eb < ea]] = True  # an undecided neighbour comes earlier: must wait
                chosen = undecided & ~blocked
                keep_local |= chosen
                undecided &= ~chosen
                undecided[eb[chosen[ea]]] = False  # neighbours of a kept point are removed
            removed[other[keep_local[a]]] = True  # every neighbour of a kept point, any chunk
            kept[ids[keep_local]] = True
            removed[ids[keep_local]] = False  # its own zero-distance pair marked it too
            removed[ids[~keep_local]] = True
            position[ids] = -1
        report(progress, "thinning", min(start + chunk, n), n)
    return np.flatnonzero(kept)


def in_obs_mask(points: np.ndarray, obs: ObsMask) -> np.ndarray:
    """Boolean [N]: the point's voxel lies in the grid and is set in the observation mask."""
    points = np.asarray(points, dtype=np.float64)
    # Matlab: Qv = round((Q - BB(1,:)) / Res + 1), valid 1..size. For v >= 0 Matlab's
    # round (half away from zero) is floor(v + 0.5); for v < 0 both give an index <= 0,
    # which is out of the grid either way.
    voxel = np.floor((points - obs.bb[0]) / obs.res + 1.0 + 0.5) - 1.0
    shape = np.asarray(obs.mask.shape)
    inside = ((voxel >= 0) & (voxel < shape)).all(axis=1)
    result = np.zeros(len(points), dtype=bool)
    ix = voxel[inside].astype(np.int64)
    result[inside] = obs.mask[ix[:, 0], ix[:, 1], ix[:, 2]]
    return result


def above_plane(points: np.ndarray, plane: np.ndarray) -> np.ndarray:
    """Boolean [N]: ``plane . [x y z 1] > 0``."""
    points = np.asarray(points, dtype=np.float64)
    plane = np.asarray(plane, dtype=np.float64).ravel()
    return points @ plane[:3] + plane[3] > 0


def in_search_box(points: np.ndarray, bb: np.ndarray, cell: float = SEARCH_CELL_MM) -> np.ndarray:
    """Boolean [N]: inside the cells ``MaxDistCP`` searches.

    It tiles ``floor((BB[1] - BB[0]) / cell) + 1`` cells per axis from ``BB[0]``, half-open,
    so the searched box runs a little past ``BB[1]``.
    """
    points = np.asarray(points, dtype=np.float64)
    bb = np.asarray(bb, dtype=np.float64)
    cells = np.floor((bb[1] - bb[0]) / cell) + 1.0
    high = bb[0] + cells * cell
    return ((points >= bb[0]) & (points < high)).all(axis=1)


def dtu_metrics(
    pred: np.ndarray,
    stl: np.ndarray,
    obs: ObsMask,
    plane: np.ndarray,
    *,
    tau: float = 1.0,
    max_dist: float = MAX_DIST_MM,
    min_dist: float = DOWNSAMPLE_MM,
    seed: int = 0,
    workers: int = 1,
    progress: Optional[ProgressFn] = None,
    thresholds: Optional[Sequence[float]] = None,
) -> dict:
    """DTU accuracy / completeness (mm) of ``pred`` against the STL points of one scan.

    Returns the keys of :data:`pointcloud.METRIC_KEYS`; ``points`` counts the thinned
    predicted points inside the mask and the STL points above the plane.
    """
    pred = as_points(pred, "pred")
    stl = as_points(stl, "gt")
    reduced = pred[reduce_points(pred, min_dist, seed=seed, progress=progress)]

    data_used = in_obs_mask(reduced, obs)
    if not data_used.any():
        raise EmptyCloudError("pred", "no predicted point lies inside the observation mask")
    stl_used = above_plane(stl, plane)
    if not stl_used.any():
        raise EmptyCloudError("gt", "no ground-truth point lies above the plane")

    q_data = reduced[data_used]
    q_stl = stl[stl_used]
    d_data = nearest_distances(q_data, cKDTree(stl), workers=workers, progress=progress, label="accuracy")
    d_stl = nearest_distances(q_stl, cKDTree(reduced), workers=workers, progress=progress, label="completeness")
    # Outside the searched cells MaxDistCP reports its cell size (60 mm) whatever the true
    # distance, so with the official 20 mm threshold such a point is always an outlier.
    d_data[~in_search_box(q_data, obs.bb)] = SEARCH_CELL_MM
    d_stl[~in_search_box(q_stl, obs.bb)] = SEARCH_CELL_MM
    return distance_metrics(
        d_data,
        d_stl,
        tau,
        max_dist,
        beyond="drop",
        points={"pred": int(len(q_data)), "gt": int(len(q_stl))},
        thresholds=thresholds,
    )
