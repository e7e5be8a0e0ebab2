"""Write MVSNet cam files (used for the cameras of the output depth maps)."""
from __future__ import annotations

import os

import numpy as np

from .atomic import write_bytes_atomic
from .camera import Camera


def format_cam(cam: Camera, depth_values: np.ndarray | None = None) -> str:
    lines = ["extrinsic"]
    lines += [" ".join(repr(float(v)) for v in row) for row in cam.extrinsic]
    lines += ["", "intrinsic"]
    lines += [" ".join(repr(float(v)) for v in row) for row in cam.K]
    lines.append("")
    if depth_values is not None and len(depth_values) > 1:
        d = np.asarray(depth_values, dtype=np.float64)
        lines.append(f"{float(d[0])!r} {float(d[1] - d[0])!r} {len(d)} {float(d[-1])!r}")
    return "\n".join(lines) + "\n"


def write_cam(path: str | os.PathLike, cam: Camera, depth_values: np.ndarray | None = None) -> None:
    write_bytes_atomic(path, format_cam(cam, depth_values).encode())
