"""``pva-fuse SCENE DEPTHS -o cloud.ply [thresholds]``: depth maps -> one coloured point cloud.

SCENE is an MVSNet-layout folder (images/, cams/, pair.txt); DEPTHS holds
``depth_est/%08d.pfm`` and ``confidence/%08d.pfm`` (and ``levels/k/...`` for ``--mmp``).
Each depth map's camera is its image's camera scaled by map size / image size.
Bad input: one line ``pva-fuse: error: <path>: <problem>`` and exit status 2.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import cv2
import numpy as np

from ..runtime.atomic import atomic_path, write_bytes_atomic
from ..runtime.cli_support import (
    add_debug_flag,
    available_cpus,
    finite,
    nonneg_int,
    positive,
    run_cli,
)
from ..runtime.errors import InputError
from ..runtime.images import load_image
from ..runtime.model_io import check_fusion_conf
from ..runtime.mvsnet_format import read_mvsnet_scene
from .depth_io import read_depth_folder, read_levels
from .filter_fuse import FusionOptions, fuse_depth_maps, map_camera
from .mmp import MMPOptions, mmp_aggregate
from .ply import write_ply

PROG = "pva-fuse"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Filter depth maps and fuse them into a coloured point cloud.")
    p.add_argument("scene", help="MVSNet-layout scene folder (images/, cams/, pair.txt)")
    p.add_argument("depths", help="folder with depth_est/ and confidence/ (and levels/k/ for --mmp)")
    p.add_argument("-o", "--output", required=True, help="output .ply (binary, x y z red green blue)")
    p.add_argument("--conf", type=finite, default=None, help="photometric threshold: keep confidence > CONF (default: the calibrated value of the model named in DEPTHS/summary.json, else 0.9)")
    p.add_argument("--min-views", type=nonneg_int, default=3, help="consistent sources needed (3)")
    p.add_argument("--reproj", type=positive(float), default=1.0, help="reprojection error limit, map pixels (1)")
    p.add_argument("--rel-depth", type=positive(float), default=0.01, help="relative depth difference limit (0.01)")
    p.add_argument("--max-sources", type=positive(int), default=None, help="check only the first N pair.txt sources")
    p.add_argument("--mmp", action="store_true", help="refine level 0 from DEPTHS/levels/k first (MMP)")
    p.add_argument("--eps-low", type=finite, default=0.5, help="MMP: replace where confidence < EPS_LOW (0.5)")
    p.add_argument("--eps-high", type=finite, default=0.9, help="MMP: ...by the coarser level where its confidence > EPS_HIGH (0.9)")
    p.add_argument(
        "--edge-rel",
        type=positive(float),
        default=0.05,
        help="MMP: coarse neighbours differing in depth by more than this fraction straddle an edge (0.05)",
    )
    p.add_argument(
        "--upsample",
        type=positive(int),
        default=1,
        help="fuse maps upsampled by this factor (PVA-MVSNet: 2, with --reproj 0.5 --rel-depth 0.005)",
    )
    p.add_argument("--voxel", type=positive(float), default=None, help="down-sample the cloud to one point per voxel")
    p.add_argument(
        "--workers", type=nonneg_int, default=0, help="reference views fused at once, in threads (default 0: one per CPU)"
    )
    p.add_argument("--save-masks", metavar="DIR", help="write %%08d_{photo,geo,final}.png masks here")
    p.add_argument("--stats", metavar="JSON", help="write per-view statistics here")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary line")
    add_debug_flag(p)
    return p


def _check_output(path: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise InputError(path, "output folder does not exist")
    if os.path.isdir(path):
        raise InputError(path, "output is a folder, expected a .ply file name")


def _write_mask(path: str, mask: np.ndarray) -> None:
    ok, buf = cv2.imencode(".png", mask.astype(np.uint8) * 255)
    if not ok:
        raise InputError(path, "cannot encode mask")
    write_bytes_atomic(path, buf.tobytes())


def model_threshold(depths_dir: str, default: float) -> float:
    """The photometric threshold recorded for the model that made the maps
    (pva-infer's summary.json, ``model.fusion_conf``), else ``default``."""
    path = os.path.join(depths_dir, "summary.json")
    if not os.path.isfile(path):
        return default
    try:
        with open(path) as f:
            value = json.load(f).get("model", {}).get("fusion_conf")
    except (OSError, ValueError, AttributeError):
        raise InputError(path, "unreadable summary.json; pass --conf to fuse without it") from None
    if value is None:
        return default
    try:
        return check_fusion_conf(value, "model.fusion_conf")
    except ValueError as e:
        raise InputError(path, f"{e}; pass --conf") from None


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    _check_output(args.output)
    for extra in (args.stats,):
        if extra:
            _check_output(extra)
    conf = model_threshold(args.depths, FusionOptions.conf) if args.conf is None else args.conf
    scene = read_mvsnet_scene(args.scene)
    ids = sorted(scene.views)
    if args.mmp:
        levels = read_levels(args.depths, ids)
        depths, confs = levels[0]
    else:
        depths, confs = read_depth_folder(args.depths, ids)
    if not depths:
        raise InputError(os.path.join(args.depths, "depth_est"), "no depth maps for the views of pair.txt")
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a))
    skipped = [v for v in scene.pairs if v not in depths]
    if skipped:
        say(f"{PROG}: note: no depth map for views {skipped}; they are neither references nor sources")

    # The image is decoded once here for its size (camera scale) and again when its
    # colours are needed, so that only one image is in memory at a time.
    cameras = {}
    for v in depths:
        h, w = load_image(scene.views[v].image_path).shape[:2]
        cameras[v] = map_camera(scene.views[v].camera, (w, h), depths[v].shape)

    if args.mmp:
        mmp_opt = MMPOptions(
            eps_low=args.eps_low,
            eps_high=args.eps_high,
            reproj=args.reproj,
            rel_depth=args.rel_depth,
            min_views=args.min_views,
            max_sources=args.max_sources,
            edge_rel=args.edge_rel,
        )
        depths, confs, mstats = mmp_aggregate(cameras, levels, scene.pairs, mmp_opt)
        for k in sorted({s.level for s in mstats}, reverse=True):
            cand = sum(s.candidates for s in mstats if s.level == k)
            rep = sum(s.replaced for s in mstats if s.level == k)
            say(f"MMP level {k + 1} -> {k}: replaced {rep} of {cand} low-confidence pixels")

    opt = FusionOptions(
        conf=conf,
        min_views=args.min_views,
        reproj=args.reproj,
        rel_depth=args.rel_depth,
        max_sources=args.max_sources,
        upsample=args.upsample,
        voxel=args.voxel,
        geo_all_pixels=bool(args.save_masks),
        keep_masks=bool(args.save_masks),
        workers=args.workers or available_cpus(),
    )
    points, colors, stats = fuse_depth_maps(
        cameras, depths, confs, lambda v: load_image(scene.views[v].image_path), scene.pairs, opt
    )
    for s in stats:
        geo = "-" if s.geo is None else f"{s.geo:.4f}"
        miss = f" (no depth map: sources {s.missing_sources})" if s.missing_sources else ""
        say(f"view {s.view:3d}: photo {s.photo:.4f} geo {geo} final {s.final:.4f} points {s.points}{miss}")
    bad = [(s.view, s.nonfinite_depth) for s in stats if s.nonfinite_depth]
    if bad:
        total = sum(n for _, n in bad)
        print(f"{PROG}: note: dropped {total} non-finite depth values in views {[v for v, _ in bad]}", file=sys.stderr)

    if args.save_masks:
        os.makedirs(args.save_masks, exist_ok=True)
        for s in stats:
            for name, m in s.masks.items():
                _write_mask(os.path.join(args.save_masks, f"{s.view:08d}_{name}.png"), m)
    write_ply(args.output, points, colors)
    if args.stats:
        with atomic_path(args.stats) as tmp:
            with open(tmp, "w") as f:
                json.dump({"points": int(len(points)), "views": [s.as_dict() for s in stats]}, f, indent=1)
    print(f"{PROG}: {len(points)} points from {len(stats)} views (confidence > {conf:g}) -> {args.output} ({time.perf_counter() - t0:.2f} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_cli(PROG, build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
