"""Middlebury multi-view stereo layout: ``*_par.txt`` next to the images.

Each line after the count: ``name k11..k33 r11..r33 t1 t2 t3`` with P = K [R | t].
No depth ranges or view pairs: those come from ``--bbox`` / ``--depth-range``
and from camera geometry (see :mod:`pvamvs.runtime.depth_range`,
:mod:`pvamvs.runtime.view_selection`).
"""
from __future__ import annotations

import glob
import os

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.core.images import image_size
from pvamvs.runtime.scene import Scene, View


def find_par_file(root: str) -> str | None:
    hits = sorted(glob.glob(os.path.join(root, "*_par.txt")))
    return hits[0] if hits else None


def read_par_file(path: str) -> list[tuple[str, Camera]]:
    try:
        with open(path, "r", encoding="utf-8", errors="replace") as f:
            lines = [ln.split() for ln in f.read().splitlines() if ln.strip()]
    except OSError as e:
        raise InputError(path, f"cannot read ({e.strerror})") from None
    if not lines:
        raise InputError(path, "empty parameter file")
    try:
        count = int(lines[0][0])
    except ValueError:
        raise InputError(path, f"first line must be the image count, got {lines[0][0][:20]!r}") from None
    if len(lines) - 1 != count:
        raise InputError(path, f"says {count} images but has {len(lines) - 1} camera lines")
    out = []
    for i, parts in enumerate(lines[1:], start=2):
        if len(parts) != 22:
            raise InputError(path, f"line {i}: expected a name and 21 numbers, got {len(parts) - 1} values")
        try:
            vals = np.array([float(v) for v in parts[1:]])
        except ValueError:
            raise InputError(path, f"line {i}: non-numeric camera value") from None
        if not np.all(np.isfinite(vals)):
            raise InputError(path, f"line {i}: non-finite camera value")
        K = vals[:9].reshape(3, 3)
        E = np.eye(4)
        E[:3, :3] = vals[9:18].reshape(3, 3)
        E[:3, 3] = vals[18:21]
        if abs(np.linalg.det(E[:3, :3])) < 1e-6:
            raise InputError(path, f"line {i}: singular rotation")
        out.append((parts[0], Camera(K, E)))
    return out


def read_middlebury_scene(root: str | os.PathLike) -> Scene:
    root = os.fspath(root)
    par = find_par_file(root)
    if par is None:
        raise InputError(root, "no *_par.txt camera file (Middlebury layout)")
    views = {}
    for vid, (name, cam) in enumerate(read_par_file(par)):
        img = os.path.join(root, name)
        if not os.path.isfile(img):
            raise InputError(img, f"missing image named in {os.path.basename(par)}")
        views[vid] = View(vid, img, cam.with_size(image_size(img)), name=os.path.splitext(name)[0])
    return Scene(root=root, views=views, pairs={}, format="middlebury")
