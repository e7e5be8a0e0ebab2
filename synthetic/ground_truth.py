"""Ground-truth point clouds of a synthetic scene, for scoring fused clouds.

Points are back-projected from the exact depth maps, so they cover exactly the
surfaces some camera sees (sampling the analytic surfaces instead would count
never-seen backs and undersides against completeness). With ``step`` = 4 the
samples sit on the rays of the network's 1/4-resolution depth maps (map pixel
(x, y) is image pixel (4x, 4y)), so the ground truth is as dense as the
predicted cloud can be.
"""
from __future__ import annotations

import os

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.core.mvsnet_files import read_cam_file, read_pair_file
from pvamvs.core.pfm import read_pfm
from pvamvs.synthetic.pairs import sample_points


def gt_points(cameras: list[Camera] | dict[int, Camera], depths, step: int = 4) -> np.ndarray:
    """float64 [M,3]: every ``step``-th pixel of every depth map with depth > 0."""
    if isinstance(cameras, dict):
        keys = sorted(cameras)
        cameras = [cameras[k] for k in keys]
        depths = [depths[k] for k in keys]
    if step < 1:
        raise ValueError(f"step must be >= 1, got {step}")
    parts = [sample_points(c, np.asarray(d), step) for c, d in zip(cameras, depths)]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def read_scene_depths(scene_dir: str | os.PathLike) -> tuple[dict[int, Camera], dict[int, np.ndarray]]:
    """Cameras and ``depths/%08d.pfm`` of every view in a generated scene's pair.txt."""
    root = os.fspath(scene_dir)
    pair_path = os.path.join(root, "pair.txt")
    if not os.path.isfile(pair_path):
        raise InputError(pair_path, "missing pair file (not a generated scene folder)")
    views = sorted(read_pair_file(pair_path))
    cams, depths = {}, {}
    for v in views:
        dpath = os.path.join(root, "depths", f"{v:08d}.pfm")
        if not os.path.isfile(dpath):
            raise InputError(dpath, f"missing ground-truth depth for view {v}")
        cams[v] = read_cam_file(os.path.join(root, "cams", f"{v:08d}_cam.txt"))
        depths[v] = read_pfm(dpath)
        if depths[v].ndim != 2:
            raise InputError(dpath, "ground-truth depth must be a one-channel PFM")
    return cams, depths


def scene_gt_points(scene_dir: str | os.PathLike, step: int = 4) -> np.ndarray:
    cams, depths = read_scene_depths(scene_dir)
    return gt_points(cams, depths, step)


def median_scene_depth(depths) -> float:
    """Median of all valid depths (the issue's tau is 0.5% of it)."""
    values = depths.values() if isinstance(depths, dict) else depths
    valid = np.concatenate([np.asarray(d)[np.asarray(d) > 0] for d in values])
    return float(np.median(valid))
