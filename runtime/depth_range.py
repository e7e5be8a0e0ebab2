"""Depth range of each view when the scene format does not give one.

Order of preference (the first that applies wins):
1. ``--depth-range MIN MAX`` for every view;
2. the cam file's depth line (MVSNet layout);
3. the sparse points the view observes: the 1st and 99th depth percentiles,
   widened by 10% (points are noisy and sparse at the scene's extremes);
4. ``--bbox``: the depths of the box's 8 corners in the view, widened by 2%;
otherwise an error that says which of these to give.
"""
from __future__ import annotations

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.runtime.scene import Scene

MIN_POINTS = 8


def depths_in_view(cam: Camera, points: np.ndarray) -> np.ndarray:
    """z of world points [M,3] in the camera frame."""
    return (points @ cam.R.T + cam.t)[:, 2]


def range_from_points(cam: Camera, points: np.ndarray, margin: float = 0.1) -> tuple[float, float] | None:
    z = depths_in_view(cam, points)
    z = z[np.isfinite(z) & (z > 0)]
    if len(z) < MIN_POINTS:
        return None
    lo, hi = np.percentile(z, [1, 99])
    return float(lo * (1 - margin)), float(hi * (1 + margin))


def bbox_corners(bbox: tuple[float, ...]) -> np.ndarray:
    x0, y0, z0, x1, y1, z1 = bbox
    return np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (z0, z1)], dtype=np.float64)


def range_from_bbox(cam: Camera, bbox: tuple[float, ...], margin: float = 0.02) -> tuple[float, float] | None:
    z = depths_in_view(cam, bbox_corners(bbox))
    if np.any(z <= 0):
        return None  # the camera is inside or beside the box: no finite range
    return float(z.min() * (1 - margin)), float(z.max() * (1 + margin))


def assign_depth_ranges(
    scene: Scene, depth_range: tuple[float, float] | None = None, bbox: tuple[float, ...] | None = None
) -> dict[int, str]:
    """Fill ``depth_min``/``depth_max`` of cameras lacking them; returns, per
    view, where its range came from."""
    origin = {}
    for vid, view in scene.views.items():
        cam = view.camera
        if depth_range is not None:
            cam.depth_min, cam.depth_max = depth_range
            cam.depth_interval = None
            origin[vid] = "--depth-range"
            continue
        if cam.depth_min is not None and (cam.depth_interval is not None or cam.depth_max is not None):
            origin[vid] = "cam file"
            continue
        rng = None
        if scene.points is not None and len(scene.points):
            pts = scene.points[view.point_ids] if view.point_ids is not None and len(view.point_ids) else scene.points
            rng = range_from_points(cam, pts)
            if rng:
                origin[vid] = "sparse points"
        if rng is None and bbox is not None:
            rng = range_from_bbox(cam, bbox)
            if rng:
                origin[vid] = "--bbox"
        if rng is None:
            raise InputError(
                view.image_path,
                "no depth range for this view: give --depth-range MIN MAX or --bbox X0 Y0 Z0 X1 Y1 Z1"
                + ("" if bbox is None else " (the box is not in front of this camera)"),
            )
        cam.depth_min, cam.depth_max = rng
        cam.depth_interval = None
    return origin
