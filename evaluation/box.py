"""Distances of points to an axis-aligned box: the check of a real capture whose object's
box is known but whose surface is not (the Middlebury temple's box)."""
from __future__ import annotations

from typing import Sequence

import numpy as np


def distance_to_box(points: np.ndarray, bbox: Sequence[float]) -> np.ndarray:
    """Euclidean distance of each point [N,3] to the box (xmin, ymin, zmin, xmax, ymax,
    zmax); 0 inside."""
    lo, hi = np.asarray(bbox[:3], np.float64), np.asarray(bbox[3:], np.float64)
    return np.linalg.norm(np.maximum(np.maximum(lo - points, points - hi), 0), axis=1)
