"""Depth hypotheses per reference view, in MVSNet's conventions."""
from __future__ import annotations

import numpy as np

from pvamvs.core.camera import Camera

# how hypotheses are spaced: evenly in depth or in inverse depth
SAMPLINGS = ("linear", "inverse")


def depth_hypotheses(
    cam: Camera,
    num: int,
    sampling: str = "linear",
    interval_scale: float = 1.0,
    depth_range: tuple[float, float] | None = None,
) -> np.ndarray:
    """``num`` float32 depths for the reference camera.

    linear: ``depth_min + i * interval * interval_scale`` for i < num (MVSNet).
    inverse: ``1 / linspace(1/dmin, 1/dmax, num, endpoint=False)`` with
    ``dmax = dmin + D_file * interval`` (D_file = the cam file's plane count,
    else ``num``), i.e. uniform steps in inverse depth.
    With ``depth_range`` (or a camera with depth_min/depth_max but no interval,
    as COLMAP, Middlebury and --bbox give) linear spans [dmin, dmax) in ``num``
    steps and inverse as above.
    """
    if depth_range is None and cam.depth_interval is None:
        if cam.depth_min is None or cam.depth_max is None:
            raise ValueError("the camera has no depth range")
        depth_range = (cam.depth_min, cam.depth_max)
    if depth_range is not None:
        dmin, dmax = depth_range
        interval = (dmax - dmin) / num
    else:
        dmin = cam.depth_min
        interval = cam.depth_interval * interval_scale
        d_file = cam.depth_num if cam.depth_num else num
        dmax = dmin + d_file * interval
    if sampling == "linear":
        values = dmin + np.arange(num, dtype=np.float64) * interval
    elif sampling == "inverse":
        values = 1.0 / np.linspace(1.0 / dmin, 1.0 / dmax, num, endpoint=False)
    else:
        raise ValueError(f"unknown depth sampling {sampling!r}")
    return values.astype(np.float32)
