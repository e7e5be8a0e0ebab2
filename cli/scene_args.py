"""The scene flags ``pva-infer`` and ``pva-fuse`` share, declared once."""
from __future__ import annotations

import argparse

from pvamvs.core.errors import InputError
from pvamvs.runtime.scene import Scene

SCENE_FORMATS = ("mvsnet", "colmap", "middlebury")


def add_scene_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=SCENE_FORMATS, help="scene layout (default: detected)")
    p.add_argument("--depth-range", type=float, nargs=2, metavar=("MIN", "MAX"), help="every view's depth range (overrides the scene's)")
    p.add_argument("--bbox", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"), help="scene bounding box, for depth ranges the scene lacks")


def load_scene_from_args(args: argparse.Namespace, need_depth_ranges: bool = True) -> Scene:
    from pvamvs.runtime.scene_loader import load_scene

    if args.depth_range and not (0 < args.depth_range[0] < args.depth_range[1]):
        raise InputError(None, f"--depth-range needs 0 < MIN < MAX, got {args.depth_range}")
    if args.bbox and not all(a < b for a, b in zip(args.bbox[:3], args.bbox[3:])):
        raise InputError(None, "--bbox needs X0 < X1, Y0 < Y1 and Z0 < Z1")
    return load_scene(
        args.scene,
        args.format,
        depth_range=tuple(args.depth_range) if args.depth_range else None,
        bbox=tuple(args.bbox) if args.bbox else None,
        need_depth_ranges=need_depth_ranges,
    )
