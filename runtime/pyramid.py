"""Network-ready images: undistorted, capped, and at each pyramid level resized
to multiples of 32 with K adjusted.

Rule: level k of a W x H image is resized to (round(W / 2^k / 32) * 32,
round(H / 2^k / 32) * 32), at least 32 each, with K's rows scaled by the exact
per-axis ratios. Nothing is cropped or padded, so every level sees the whole
field of view and a depth map's camera is always the image camera scaled by
(map width / image width, map height / image height).
"""
from __future__ import annotations

import cv2
import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.images import load_image
from pvamvs.core.onnx_contract import SIZE_MULTIPLE
from pvamvs.runtime.scene import View


def base_image(view: View, max_size: int | None = None) -> tuple[np.ndarray, Camera]:
    """The view's image as the network's level 0 starts from, and its camera."""
    img = load_image(view.image_path)
    cam = view.camera
    h, w = img.shape[:2]
    if cam.size is not None and cam.size != (w, h):
        cw, ch = cam.size
        cam = cam.scaled(w / cw, h / ch)
    elif cam.size is None:
        cam = cam.with_size((w, h))
    if view.distortion is not None:
        # Keep K: the undistorted image is the pinhole image of the same camera.
        img = cv2.undistort(img, cam.K, np.asarray(view.distortion, dtype=np.float64))
    nw, nh = capped_size(w, h, max_size)
    if (nw, nh) != (w, h):
        img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA)
        cam = cam.scaled(nw / w, nh / h)
    return img, cam


def capped_size(width: int, height: int, max_size: int | None) -> tuple[int, int]:
    """The size a width x height image is brought to by ``max_size`` (its longest side)."""
    if max_size and max(height, width) > max_size:
        s = max_size / max(height, width)
        return max(1, int(round(width * s))), max(1, int(round(height * s)))
    return width, height


def level_size(width: int, height: int, level: int, factor: float = 2.0) -> tuple[int, int]:
    s = factor**-level
    tw = max(SIZE_MULTIPLE, int(round(width * s / SIZE_MULTIPLE)) * SIZE_MULTIPLE)
    th = max(SIZE_MULTIPLE, int(round(height * s / SIZE_MULTIPLE)) * SIZE_MULTIPLE)
    return tw, th


def resize_to(image: np.ndarray, camera: Camera, width: int, height: int) -> tuple[np.ndarray, Camera]:
    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image, camera
    interp = cv2.INTER_AREA if width * height < w * h else cv2.INTER_LINEAR
    out = cv2.resize(image, (width, height), interpolation=interp)
    return np.ascontiguousarray(out), camera.scaled(width / w, height / h)


def level_image(image: np.ndarray, camera: Camera, level: int, factor: float = 2.0) -> tuple[np.ndarray, Camera]:
    """The image and camera of pyramid level ``level`` (see module docstring)."""
    h, w = image.shape[:2]
    return resize_to(image, camera, *level_size(w, h, level, factor))
