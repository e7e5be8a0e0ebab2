"""Voxel down-sampling of a coloured point cloud.

``voxel_downsample(points, colors, voxel) -> (points float32 [K,3], colors uint8 [K,3])``
    One point per occupied cube of side ``voxel`` (world units, grid anchored at the
    origin): the mean of its points and of their colours. Output ordered by voxel.
"""
from __future__ import annotations

import numpy as np


def voxel_downsample(points: np.ndarray, colors: np.ndarray, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    if not (voxel > 0 and np.isfinite(voxel)):
        raise ValueError(f"voxel size must be a positive number, got {voxel}")
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    cells = np.floor(pts / voxel).astype(np.int64)
    _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.ravel()
    k = len(counts)
    out_p = np.empty((k, 3))
    out_c = np.empty((k, 3))
    col = np.asarray(colors, dtype=np.float64)
    for j in range(3):
        out_p[:, j] = np.bincount(inverse, weights=pts[:, j], minlength=k) / counts
        out_c[:, j] = np.bincount(inverse, weights=col[:, j], minlength=k) / counts
    return out_p.astype(np.float32), np.clip(np.rint(out_c), 0, 255).astype(np.uint8)
