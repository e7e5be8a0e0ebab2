"""Image loading: any 8/16-bit grey, RGB or RGBA file -> float32 RGB in [0, 1].

A PNG or JPEG whose header declares more than ``max_image_pixels()`` pixels
(default 2**28, about 16k x 16k; env ``PVA_MAX_IMAGE_PIXELS``) is refused before
its pixels are decoded: a few hundred bytes can declare an image that would take
tens of gigabytes (a decompression bomb). Other formats rely on OpenCV's own cap
(2**30 pixels) and are checked after decoding.
"""
from __future__ import annotations

import io
import os

import cv2
import numpy as np

from pvamvs.core.errors import InputError

MAX_PIXELS_ENV = "PVA_MAX_IMAGE_PIXELS"
DEFAULT_MAX_PIXELS = 1 << 28


def max_image_pixels() -> int:
    """The largest width x height accepted (``PVA_MAX_IMAGE_PIXELS``, default 2**28)."""
    text = os.environ.get(MAX_PIXELS_ENV, "").strip()
    if not text:
        return DEFAULT_MAX_PIXELS
    try:
        value = int(float(text))
    except ValueError:
        value = 0
    if value <= 0:
        raise InputError(None, f"{MAX_PIXELS_ENV} must be a positive number of pixels, got {text[:40]!r}")
    return value


def check_image_size(path: str, width: int, height: int, decoded: bool = False) -> None:
    """InputError when a declared (or, ``decoded``, a decoded) size is empty or
    over :func:`max_image_pixels`."""
    limit = max_image_pixels()
    what = "image is" if decoded else "image header declares"
    if width <= 0 or height <= 0:
        raise InputError(path, f"{what} an empty size {width}x{height}")
    if width * height > limit:
        raise InputError(
            path,
            f"{what} {width}x{height} pixels ({width * height:,}), over the limit of {limit:,} ({MAX_PIXELS_ENV})"
            + ("" if decoded else "; refused before decoding"),
        )


def image_size(path: str | os.PathLike) -> tuple[int, int]:
    """(width, height) from a PNG or JPEG header without decoding the pixels;
    other formats are decoded. InputError for a size over the limit."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
            size = _png_size(head) or _jpeg_size(f, head)
    except OSError as e:
        raise InputError(path, f"cannot read image ({e.strerror})") from None
    if size is None:
        h, w = load_image(path).shape[:2]
        return w, h
    check_image_size(path, *size)
    return size


def _declared_size(data: bytes) -> tuple[int, int] | None:
    head = data[: 1 << 16]
    return _png_size(head) or _jpeg_size(io.BytesIO(data), head)


def _png_size(head: bytes) -> tuple[int, int] | None:
    if head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def _jpeg_size(f, head: bytes) -> tuple[int, int] | None:
    """Width and height of the first start-of-frame segment (SOF0-15 but DHT, JPG, DAC)."""
    if head[:2] != b"\xff\xd8":
        return None
    f.seek(2)
    while True:
        marker = f.read(2)
        if len(marker) < 2 or marker[0] != 0xFF:
            return None
        kind = marker[1]
        if kind in (0xD8, 0x01) or 0xD0 <= kind <= 0xD7:
            continue
        length = int.from_bytes(f.read(2), "big")
        if 0xC0 <= kind <= 0xCF and kind not in (0xC4, 0xC8, 0xCC):
            seg = f.read(5)
            if len(seg) < 5:
                return None
            return int.from_bytes(seg[3:5], "big"), int.from_bytes(seg[1:3], "big")
        if length < 2:
            return None
        f.seek(length - 2, os.SEEK_CUR)


def read_pixels(path: str | os.PathLike) -> np.ndarray:
    """[H,W,3] RGB as stored: uint8, uint16 or float32 (no conversion to [0,1];
    a colour lookup needs only a few of the pixels)."""
    path = os.fspath(path)
    try:
        data = np.fromfile(path, dtype=np.uint8) if os.path.isfile(path) else None
    except OSError as e:
        raise InputError(path, f"cannot read image ({e.strerror})") from None
    if data is None:
        raise InputError(path, "no such image file")
    declared = _declared_size(data.tobytes())
    if declared is not None:
        check_image_size(path, *declared)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise InputError(path, "cannot decode image (corrupt, truncated or unsupported format)")
    check_image_size(path, img.shape[1], img.shape[0], decoded=True)
    if img.dtype not in (np.uint8, np.uint16, np.float32):
        raise InputError(path, f"unsupported pixel type {img.dtype}")
    if img.ndim == 2:
        return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    if img.shape[2] == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    raise InputError(path, f"unsupported channel count {img.shape[2]}")


def to_unit_range(img: np.ndarray) -> np.ndarray:
    """:func:`read_pixels`' array as float32 in [0,1] (uint8 / 255, uint16 / 65535)."""
    if img.dtype == np.float32:
        return img
    scale = np.float32(255.0 if img.dtype == np.uint8 else 65535.0)
    return (img.astype(np.float32) / scale).clip(0.0, 1.0)


def load_image(path: str | os.PathLike) -> np.ndarray:
    """[H,W,3] float32 RGB in [0,1] (uint8 / 255, uint16 / 65535)."""
    return to_unit_range(read_pixels(path))
