"""Open any supported scene folder: detect the layout, then fill what it lacks
(depth ranges, source views)."""
from __future__ import annotations

import os

from pvamvs.core.errors import InputError
from pvamvs.runtime.colmap_format import find_sparse_model, read_colmap_scene
from pvamvs.runtime.depth_range import assign_depth_ranges
from pvamvs.runtime.middlebury_format import find_par_file, read_middlebury_scene
from pvamvs.runtime.mvsnet_format import is_mvsnet_scene, read_mvsnet_scene
from pvamvs.runtime.scene import Scene
from pvamvs.runtime.view_selection import select_views

FORMATS = ("mvsnet", "colmap", "middlebury")


def detect_format(root: str) -> str:
    if not os.path.isdir(root):
        raise InputError(root, "no such scene folder")
    if is_mvsnet_scene(root):
        return "mvsnet"
    if find_sparse_model(root) is not None:
        return "colmap"
    if find_par_file(root) is not None:
        return "middlebury"
    if not os.listdir(root):
        raise InputError(root, "scene folder is empty")
    raise InputError(root, "not a scene: expected images/+cams/+pair.txt (MVSNet), sparse/ (COLMAP) or *_par.txt (Middlebury)")


def read_scene(root: str | os.PathLike, format: str | None = None) -> Scene:
    """The views (images and cameras) and pairs as the scene's files give them, with no
    depth ranges or view selection added (:func:`load_scene` adds those)."""
    root = os.fspath(root)
    fmt = format or detect_format(root)
    reader = {"mvsnet": read_mvsnet_scene, "colmap": read_colmap_scene, "middlebury": read_middlebury_scene}.get(fmt)
    if reader is None:
        raise InputError(None, f"unknown scene format {fmt!r} (choose from {', '.join(FORMATS)})")
    scene = reader(root)
    if not scene.views:
        raise InputError(root, "the scene has no views")
    return scene


def load_scene(
    root: str | os.PathLike,
    format: str | None = None,
    depth_range: tuple[float, float] | None = None,
    bbox: tuple[float, ...] | None = None,
    num_sources: int = 10,
    need_depth_ranges: bool = True,
) -> Scene:
    """Read the scene; give every view a depth range and a ranked source list.

    ``scene.notes`` records where ranges and pairs came from. Without
    ``need_depth_ranges`` (fusing existing maps), views the scene gives no range
    are left without one instead of refused.
    """
    scene = read_scene(root, format)
    try:
        origins = assign_depth_ranges(scene, depth_range, bbox)
        scene.notes.append(f"depth ranges from {', '.join(sorted(set(origins.values())))}")
    except InputError:
        if need_depth_ranges:
            raise
        scene.notes.append("no depth ranges")
    if not scene.pairs:
        ranked = select_views(scene, num_sources)
        scene.pairs = {v: [s for s, _ in srcs] for v, srcs in ranked.items()}
        scene.pair_scores = ranked
        how = "sparse covisibility" if scene.points is not None and len(scene.points) else "camera geometry"
        scene.notes.append(f"source views selected from {how} (MVSNet score)")
    return scene
