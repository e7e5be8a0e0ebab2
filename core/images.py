"""Image loading: any 8/16-bit grey, RGB or RGBA file -> float32 RGB in [0, 1]."""
from __future__ import annotations

import os

import cv2
import numpy as np

from pvamvs.core.errors import InputError


def load_image(path: str | os.PathLike) -> np.ndarray:
    """[H,W,3] float32 RGB in [0,1] (uint8 / 255, uint16 / 65535)."""
    path = os.fspath(path)
    data = np.fromfile(path, dtype=np.uint8) if os.path.isfile(path) else None
    if data is None:
        raise InputError(path, "no such image file")
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise InputError(path, "cannot decode image (corrupt, truncated or unsupported format)")
    if img.dtype == np.uint8:
        scale = 255.0
    elif img.dtype == np.uint16:
        scale = 65535.0
    elif img.dtype == np.float32:
        scale = 1.0
    else:
        raise InputError(path, f"unsupported pixel type {img.dtype}")
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    elif img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    else:
        raise InputError(path, f"unsupported channel count {img.shape[2]}")
    return (img.astype(np.float32) / np.float32(scale)).clip(0.0, 1.0) if scale != 1.0 else img.astype(np.float32)
