"""Resizing depth/confidence maps in the pixel-index convention of ``Camera.scaled``.

With ``K`` scaled by ``f``, pixel ``X`` of the resized map is point ``X / f`` of the
original one (no half-pixel shift), so these helpers sample there rather than use
``cv2.resize``'s pixel-centre convention; the resized map then agrees with the
scaled camera.

``upsample_bilinear(a, factor) -> float32 [H*f, W*f]``
    Bilinear, edges replicated; NaN spreads to the pixels it touches.
``nearest_index(n_fine, n_coarse) -> int [n_fine]``
    For each fine index ``i``, the coarse index ``floor(i * n_coarse / n_fine)``.
``upsample_nearest(a, shape) -> [h, w]``
    Each fine pixel takes its coarse pixel's value (no blending across depth edges).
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


def nearest_index(n_fine: int, n_coarse: int) -> np.ndarray:
    return np.minimum(np.arange(n_fine, dtype=np.int64) * n_coarse // n_fine, n_coarse - 1)


def upsample_nearest(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    iy = nearest_index(shape[0], a.shape[0])
    ix = nearest_index(shape[1], a.shape[1])
    return a[iy[:, None], ix[None, :]]
