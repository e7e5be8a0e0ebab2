"""Per-level network inputs: resize by the pyramid factor, crop to multiples of 32."""
from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera
from .model_io import SIZE_MULTIPLE


def level_image(image: np.ndarray, camera: Camera, level: int, factor: float = 2.0) -> tuple[np.ndarray, Camera]:
    """The image and camera of pyramid level ``level`` (0 = as given).

    Level k is the image downsampled by ``factor**k`` (area filter, to avoid
    aliasing), K scaled by the exact size ratio; then the right and bottom
    edges are cropped to multiples of 32 (cropping there leaves K unchanged).
    """
    h, w = image.shape[:2]
    if level > 0:
        s = factor ** -level
        nw, nh = max(1, int(round(w * s))), max(1, int(round(h * s)))
        image = cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA)
        camera = camera.scaled(nw / w, nh / h)
        h, w = nh, nw
    ch, cw = (h // SIZE_MULTIPLE) * SIZE_MULTIPLE, (w // SIZE_MULTIPLE) * SIZE_MULTIPLE
    if ch == 0 or cw == 0:
        raise ValueError(f"level {level} image is {w}x{h}, smaller than {SIZE_MULTIPLE} pixels")
    return np.ascontiguousarray(image[:ch, :cw]), camera
