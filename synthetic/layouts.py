"""Writing rendered scenes to disk in the layouts the readers and the runtime know.

MVSNet layout (one scene per folder; what ``pva-infer`` reads)::

    images/%08d.png            the first lighting of each view
    cams/%08d_cam.txt          K at image resolution, depth line
                               ``depth_min interval num depth_max``
    pair.txt                   MVSNet view-selection scores, best first
    depths/%08d.pfm            exact depth at image resolution (0 = none)
    scene.json                 the generator's parameters (seed, rig, mix, ...)

DTU training layout (MVSNet's preprocessed ``dtu_training`` release: one
camera rig shared by every scan, depth and K at 1/4 image resolution)::

    Cameras/train/%08d_cam.txt      K / 4, depth line ``depth_min interval num depth_max``
    Cameras/pair.txt
    Rectified/<scan>_train/rect_%03d_<light>_r5000.png   (view id + 1)
    Depths/<scan>_train/depth_map_%04d.pfm               (1/4 resolution)
    Depths/<scan>_train/depth_visual_%04d.png            (255 where depth > 0)
    lists/<split>.txt                                    scan names, one a line
"""
from __future__ import annotations

import json
import os

import cv2
import numpy as np

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.camera import Camera
from pvamvs.core.errors import InputError
from pvamvs.core.mvsnet_files import format_cam, write_pair_file
from pvamvs.core.pfm import write_pfm
from pvamvs.synthetic.scene import RenderedScene

FEATURE_STRIDE = 4  # the network's depth maps are 1/4 of the image


def cam_text(cam: Camera) -> str:
    """An MVSNet cam file with the full ``depth_min interval num depth_max`` line."""
    head = format_cam(cam).rstrip("\n")
    return f"{head}\n{cam.depth_min!r} {cam.depth_interval!r} {cam.depth_num} {cam.depth_max!r}\n"


def write_png(path: str, rgb: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 RGB
        raise InputError(path, "PNG encoding failed")
    write_bytes_atomic(path, buf.tobytes())


def prepare_folder(path: str, overwrite: bool) -> None:
    """Create ``path``; refuse a non-empty one unless ``overwrite``."""
    if os.path.exists(path) and not os.path.isdir(path):
        raise InputError(path, "exists and is not a folder")
    if os.path.isdir(path) and os.listdir(path) and not overwrite:
        raise InputError(path, "output folder is not empty (pass overwrite=True / --overwrite)")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as e:
        raise InputError(path, f"cannot create folder ({e.strerror})") from None


def write_mvsnet_scene(out_dir: str | os.PathLike, scene: RenderedScene, overwrite: bool = False) -> str:
    out_dir = os.fspath(out_dir)
    prepare_folder(out_dir, overwrite)
    for sub in ("images", "cams", "depths"):
        os.makedirs(os.path.join(out_dir, sub), exist_ok=True)
    for i, (cam, imgs, depth) in enumerate(zip(scene.cameras, scene.images, scene.depths)):
        write_png(os.path.join(out_dir, "images", f"{i:08d}.png"), imgs[0])
        write_bytes_atomic(os.path.join(out_dir, "cams", f"{i:08d}_cam.txt"), cam_text(cam).encode())
        write_pfm(os.path.join(out_dir, "depths", f"{i:08d}.pfm"), depth)
    write_pair_file(os.path.join(out_dir, "pair.txt"), scene.pairs)
    write_bytes_atomic(os.path.join(out_dir, "scene.json"), (json.dumps(scene.params(), indent=1) + "\n").encode())
    return out_dir


def dtu_scan_name(seed: int) -> str:
    return f"scan{seed}"


def write_dtu_cameras(root: str, cameras: list[Camera], pairs) -> None:
    """``Cameras/train`` (K at depth-map resolution) and ``Cameras/pair.txt``, shared by all scans."""
    os.makedirs(os.path.join(root, "Cameras", "train"), exist_ok=True)
    for i, cam in enumerate(cameras):
        small = cam.scaled(1.0 / FEATURE_STRIDE)
        write_bytes_atomic(os.path.join(root, "Cameras", "train", f"{i:08d}_cam.txt"), cam_text(small).encode())
    write_pair_file(os.path.join(root, "Cameras", "pair.txt"), pairs)


def write_dtu_scan(root: str, scene: RenderedScene) -> str:
    """One scan's ``Rectified`` images (every lighting) and 1/4-resolution ``Depths``."""
    name = dtu_scan_name(scene.seed)
    rect = os.path.join(root, "Rectified", f"{name}_train")
    deps = os.path.join(root, "Depths", f"{name}_train")
    os.makedirs(rect, exist_ok=True)
    os.makedirs(deps, exist_ok=True)
    for i, (imgs, depth) in enumerate(zip(scene.images, scene.depths)):
        for light, img in enumerate(imgs):
            write_png(os.path.join(rect, f"rect_{i + 1:03d}_{light}_r5000.png"), img)
        # Pixel (x, y) of the 1/4 map is image pixel (4x, 4y): the K/4 convention.
        small = np.ascontiguousarray(depth[::FEATURE_STRIDE, ::FEATURE_STRIDE])
        write_pfm(os.path.join(deps, f"depth_map_{i:04d}.pfm"), small)
        ok, buf = cv2.imencode(".png", np.where(small > 0, 255, 0).astype(np.uint8))
        write_bytes_atomic(os.path.join(deps, f"depth_visual_{i:04d}.png"), buf.tobytes())
    return name


def write_list(root: str, split: str, names: list[str]) -> str:
    os.makedirs(os.path.join(root, "lists"), exist_ok=True)
    path = os.path.join(root, "lists", f"{split}.txt")
    write_bytes_atomic(path, ("\n".join(names) + "\n").encode())
    return path
