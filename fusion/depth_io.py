"""Reading a DEPTHS folder: ``depth_est/%08d.pfm`` and ``confidence/%08d.pfm`` per view,
and for MMP ``levels/k/{depth_est,confidence}/%08d.pfm`` (k = 0 finest, each coarser
level half the size of the one before).

``read_depth_folder(folder, view_ids) -> (depths, confs)``
    Dicts ``view -> float32 [h,w]`` for the views of ``view_ids`` that have a depth
    map; every such view must have a confidence map of the same size.
``read_levels(folder, view_ids) -> list[(depths, confs)]``
    ``levels/0``, ``levels/1``, ... up to the first missing one.
Bad input raises ``InputError`` naming the file.
"""
from __future__ import annotations

import os
from typing import Iterable

import numpy as np

from pvamvs.core.errors import InputError
from pvamvs.core.pfm import read_pfm


def _read_map(path: str) -> np.ndarray:
    a = read_pfm(path)
    if a.ndim != 2:
        raise InputError(path, f"expected a one-channel map (Pf), got {a.shape[2]} channels")
    return a


def read_depth_folder(folder: str | os.PathLike, view_ids: Iterable[int]) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    folder = os.fspath(folder)
    if not os.path.isdir(folder):
        raise InputError(folder, "no such depth folder")
    d_dir, c_dir = os.path.join(folder, "depth_est"), os.path.join(folder, "confidence")
    for sub in (d_dir, c_dir):
        if not os.path.isdir(sub):
            raise InputError(sub, "missing folder (a depth folder holds depth_est/ and confidence/)")
    depths: dict[int, np.ndarray] = {}
    confs: dict[int, np.ndarray] = {}
    for v in view_ids:
        d_path = os.path.join(d_dir, f"{v:08d}.pfm")
        if not os.path.isfile(d_path):
            continue
        c_path = os.path.join(c_dir, f"{v:08d}.pfm")
        if not os.path.isfile(c_path):
            raise InputError(c_path, f"missing confidence map for view {v} (its depth map exists)")
        d, c = _read_map(d_path), _read_map(c_path)
        if d.shape != c.shape:
            raise InputError(
                c_path, f"confidence is {c.shape[1]}x{c.shape[0]} but the depth map is {d.shape[1]}x{d.shape[0]}"
            )
        depths[v], confs[v] = d, c
    return depths, confs


def read_levels(folder: str | os.PathLike, view_ids: Iterable[int]) -> list[tuple[dict[int, np.ndarray], dict[int, np.ndarray]]]:
    folder = os.fspath(folder)
    root = os.path.join(folder, "levels")
    if not os.path.isdir(root):
        raise InputError(root, "missing folder (MMP needs levels/0, levels/1, ...)")
    ids = list(view_ids)
    levels: list[tuple[dict[int, np.ndarray], dict[int, np.ndarray]]] = []
    k = 0
    while os.path.isdir(os.path.join(root, str(k))):
        level_dir = os.path.join(root, str(k))
        depths, confs = read_depth_folder(level_dir, ids)
        if not depths:
            raise InputError(os.path.join(level_dir, "depth_est"), "no depth maps for the views of pair.txt")
        if levels:
            finer = levels[-1][0]
            for v, d in depths.items():
                if v in finer:
                    fh, fw = finer[v].shape
                    # Coarser, not necessarily exactly half: pva-infer rounds each
                    # level's image to multiples of 32 (a 320x256 scene's maps are
                    # 80x64, 40x32, 16x16). Each map's camera is scaled to its size.
                    if d.shape[0] > fh or d.shape[1] > fw:
                        raise InputError(
                            os.path.join(level_dir, "depth_est", f"{v:08d}.pfm"),
                            f"level {k} map is {d.shape[1]}x{d.shape[0]}, larger than level {k - 1}'s {fw}x{fh}",
                        )
        levels.append((depths, confs))
        k += 1
    if len(levels) < 2:
        raise InputError(root, f"MMP needs at least two levels (levels/0 and levels/1), found {len(levels)}")
    return levels
