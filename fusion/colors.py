"""Point colours: the reference image sampled where each depth-map pixel lies in it.

``sample_colors(image, x, y, map_shape) -> uint8 [N,3]``
    ``image`` is [H,W,3] RGB: float in [0, 1] (``core.images.load_image``), or
    uint8 / uint16 as stored (``core.images.read_pixels``; uint16 counts as / 65535).
    Depth-map pixel ``(x, y)`` of a map of ``map_shape`` (h, w) covering the whole
    image lies at image point ``(x * W / w, y * H / h)`` (the pixel-index convention
    of ``Camera.scaled``); the colour is bilinear there (in float, whatever the
    image's type), edges replicated.
    For 1/4-size maps that is image pixel ``(4x, 4y)`` exactly. (MVSNet_pytorch took
    ``(4x + 1, 4y + 1)``; colours therefore differ from its cloud, points do not.)
"""
from __future__ import annotations

import cv2
import numpy as np

from pvamvs.core.images import to_unit_range
from pvamvs.fusion.geometry import remap_flat


def sample_colors(image: np.ndarray, x: np.ndarray, y: np.ndarray, map_shape: tuple[int, int]) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be [H,W,3] RGB, got shape {img.shape}")
    if img.dtype == np.uint16:
        img = to_unit_range(img)
    elif img.dtype not in (np.uint8, np.float32):
        img = img.astype(np.float32)
    h, w = map_shape
    sx = img.shape[1] / w
    sy = img.shape[0] / h
    u = (np.asarray(x, np.float64) * sx).astype(np.float32)
    v = (np.asarray(y, np.float64) * sy).astype(np.float32)
    if np.array_equal(u, np.floor(u)) and np.array_equal(v, np.floor(v)):
        # whole pixels (maps at 1/k of the image): the bilinear sample is the pixel
        rgb = img[v.astype(np.intp), u.astype(np.intp)]
    else:
        rgb = remap_flat(np.ascontiguousarray(to_unit_range(img)), u, v, border=cv2.BORDER_REPLICATE)
    if rgb.dtype == np.uint8:
        return rgb
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
