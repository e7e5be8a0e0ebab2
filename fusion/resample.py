"""Resizing depth/confidence maps in the pixel-index convention of ``Camera.scaled``.

With ``K`` scaled by ``f``, pixel ``X`` of the resized map is point ``X / f`` of the
original one (no half-pixel shift), so these helpers sample there rather than use
``cv2.resize``'s pixel-centre convention; the resized map then agrees with the
scaled camera.

``upsample_bilinear(a, factor) -> float32 [H*f, W*f]``
    Bilinear, edges replicated; NaN spreads to the pixels it touches.
(MMP's edge-aware upsampling lives in ``mmp``.)
"""
from __future__ import annotations

import cv2
import numpy as np


def upsample_bilinear(a: np.ndarray, factor: int) -> np.ndarray:
    if factor == 1:
        return np.asarray(a, dtype=np.float32)
    h, w = a.shape
    xs = (np.arange(w * factor, dtype=np.float64) / factor).astype(np.float32)
    ys = (np.arange(h * factor, dtype=np.float64) / factor).astype(np.float32)
    mx, my = np.meshgrid(xs, ys)
    return cv2.remap(np.ascontiguousarray(a, dtype=np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
