"""The MVSNet scene layout as a :class:`Scene`: ``images/``, ``cams/``, ``pair.txt``."""
from __future__ import annotations

import os

from pvamvs.core.errors import InputError
from pvamvs.core.images import image_size
from pvamvs.core.mvsnet_files import find_image, read_cam_file, read_scored_pair_file
from pvamvs.runtime.scene import Scene, View


def is_mvsnet_scene(root: str) -> bool:
    return os.path.isdir(os.path.join(root, "cams")) and os.path.isdir(os.path.join(root, "images"))


def read_mvsnet_scene(root: str | os.PathLike) -> Scene:
    """Read a scene folder; every view named in pair.txt must have image and cam."""
    root = os.fspath(root)
    if not os.path.isdir(root):
        raise InputError(root, "no such scene folder")
    cams_dir, img_dir = os.path.join(root, "cams"), os.path.join(root, "images")
    for d in (cams_dir, img_dir):
        if not os.path.isdir(d):
            raise InputError(d, "missing folder (an MVSNet scene has images/, cams/ and pair.txt)")
    pair_path = os.path.join(root, "pair.txt")
    if not os.path.isfile(pair_path):
        raise InputError(pair_path, "missing pair file")
    scored = read_scored_pair_file(pair_path)
    pairs = {ref: [s for s, _ in srcs] for ref, srcs in scored.items()}
    if not pairs:
        raise InputError(pair_path, "pair file lists no views")
    ids = sorted(set(pairs) | {s for srcs in pairs.values() for s in srcs})
    views: dict[int, View] = {}
    for vid in ids:
        cam_path = os.path.join(cams_dir, f"{vid:08d}_cam.txt")
        if not os.path.isfile(cam_path) and find_image(img_dir, vid) is None:
            raise InputError(pair_path, f"unknown view id {vid}: no cams/{vid:08d}_cam.txt and no image for it")
        if not os.path.isfile(cam_path):
            raise InputError(cam_path, f"missing cam file for view {vid} named in pair.txt")
        img = find_image(img_dir, vid)
        if img is None:
            raise InputError(os.path.join(img_dir, f"{vid:08d}.*"), f"missing image for view {vid} named in pair.txt")
        views[vid] = View(vid, img, read_cam_file(cam_path).with_size(image_size(img)))
    return Scene(root=root, views=views, pairs=pairs, format="mvsnet", pair_scores=scored)
