"""Portable Float Map I/O: ``Pf`` (grey) / ``PF`` (RGB), rows stored bottom-to-top,
negative scale = little-endian."""
from __future__ import annotations

import os

import numpy as np

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.errors import InputError


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """Read a PFM file as float32 [H,W] or [H,W,3], top row first."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise InputError(path, f"cannot read PFM ({e.strerror})") from None
    lines = []
    pos = 0
    for _ in range(3):
        end = data.find(b"\n", pos)
        if end < 0:
            raise InputError(path, "bad PFM header (fewer than 3 header lines)")
        lines.append(data[pos:end].strip())
        pos = end + 1
    kind = lines[0]
    if kind not in (b"Pf", b"PF"):
        raise InputError(path, f"bad PFM header: magic {kind[:8]!r}, expected b'Pf' or b'PF'")
    try:
        w, h = (int(v) for v in lines[1].split())
        scale = float(lines[2])
    except ValueError:
        raise InputError(path, "bad PFM header: size or scale is not a number") from None
    if w <= 0 or h <= 0 or scale == 0 or not np.isfinite(scale):
        raise InputError(path, f"bad PFM header: size {w}x{h}, scale {scale}")
    channels = 3 if kind == b"PF" else 1
    count = w * h * channels
    if len(data) - pos < 4 * count:
        raise InputError(path, f"truncated PFM: {len(data) - pos} bytes of data, {4 * count} expected")
    dtype = "<f4" if scale < 0 else ">f4"
    arr = np.frombuffer(data, dtype=dtype, count=count, offset=pos).astype(np.float32)
    shape = (h, w, 3) if channels == 3 else (h, w)
    return np.ascontiguousarray(np.flipud(arr.reshape(shape)))


def encode_pfm(image: np.ndarray) -> bytes:
    image = np.asarray(image, dtype=np.float32)
    if image.ndim == 2:
        kind = b"Pf"
    elif image.ndim == 3 and image.shape[2] == 3:
        kind = b"PF"
    else:
        raise ValueError(f"PFM holds [H,W] or [H,W,3] arrays, got shape {image.shape}")
    h, w = image.shape[:2]
    if h == 0 or w == 0:
        raise ValueError(f"PFM cannot hold an empty {w}x{h} image (its reader refuses one)")
    header = kind + b"\n" + f"{w} {h}\n".encode() + b"-1.000000\n"
    return header + np.flipud(image).astype("<f4").tobytes()


def write_pfm(path: str | os.PathLike, image: np.ndarray) -> None:
    """Write little-endian PFM atomically."""
    write_bytes_atomic(path, encode_pfm(image))
