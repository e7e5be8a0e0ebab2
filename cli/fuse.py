"""``pva-fuse SCENE DEPTHS -o cloud.ply [thresholds]``: depth maps -> one coloured point cloud.

SCENE is a scene folder in any layout pva-infer reads; DEPTHS holds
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

from pvamvs.cli.scene_args import add_scene_flags, load_scene_from_args
from pvamvs.core.atomic import atomic_path, write_bytes_atomic
from pvamvs.core.cli_support import add_debug_flag, available_cpus, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.images import image_size, read_pixels
from pvamvs.core.mvsnet_files import read_pair_file
from pvamvs.core.onnx_contract import check_fusion_conf
from pvamvs.core.options import add_option_flags, options_from_args
from pvamvs.core.ply import write_ply
from pvamvs.fusion.depth_io import read_depth_folder, read_levels
from pvamvs.fusion.filter_fuse import FusionOptions, fuse_depth_maps, map_camera
from pvamvs.fusion.mmp import MMPOptions, mmp_aggregate
from pvamvs.pipeline.options import RUN_FUSION_FIELDS, RUN_MMP_FIELDS, ReconstructOptions

PROG = "pva-fuse"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=PROG, description="Filter depth maps and fuse them into a coloured point cloud.")
    p.add_argument("inputs", nargs="+", metavar="[SCENE] DEPTHS", help="the scene folder (any layout pva-infer reads) and the folder with depth_est/ and confidence/; DEPTHS alone when it is a pva-infer output whose scene is still where the run found it")
    add_scene_flags(p)
    p.add_argument("-o", "--output", required=True, help="output .ply (binary, x y z red green blue)")
    add_option_flags(p, ReconstructOptions, ["conf"], help={"conf": "photometric threshold: keep confidence > this (default: the calibrated value of the model named in DEPTHS/summary.json, else 0.9)"})
    add_option_flags(p, FusionOptions, [*RUN_FUSION_FIELDS, "upsample", "voxel"])
    add_option_flags(p, ReconstructOptions, ["threads"], help={"threads": "reference views fused at once, in threads (0: one per CPU)"})
    p.add_argument("--mmp", action="store_true", help="refine level 0 from DEPTHS/levels/k first (MMP)")
    add_option_flags(p, MMPOptions, [*RUN_MMP_FIELDS, "edge_rel"])
    p.add_argument("--save-masks", metavar="DIR", help="write %%08d_{photo,geo,final}.png masks here")
    p.add_argument("--stats", metavar="JSON", help="write per-view statistics here")
    p.add_argument("-q", "--quiet", action="store_true", help="print only the summary line")
    add_debug_flag(p)
    return p


def read_run_summary(depths_dir: str) -> dict:
    """DEPTHS/summary.json as pva-infer wrote it, or {} when there is none."""
    path = os.path.join(depths_dir, "summary.json")
    if not os.path.isfile(path):
        return {}
    try:
        with open(path) as f:
            summary = json.load(f)
        if not isinstance(summary, dict):
            raise ValueError
        return summary
    except (OSError, ValueError):
        raise InputError(path, "unreadable summary.json; pass --conf and the scene folder to fuse without it") from None


def scene_of(args: argparse.Namespace, summary: dict):
    """The scene named on the command line, else the one the run in DEPTHS read."""
    if len(args.inputs) > 2:
        raise InputError(None, f"expected [SCENE] DEPTHS, got {len(args.inputs)} folders")
    if len(args.inputs) == 2:
        args.scene, args.depths = args.inputs
    else:
        args.depths = args.inputs[0]
        recorded = summary.get("scene")
        run_scene: dict = recorded if isinstance(recorded, dict) else {}
        if not run_scene.get("root"):
            raise InputError(args.depths, "no scene recorded (no pva-infer summary.json); give the scene folder first")
        args.scene, args.format = run_scene["root"], args.format or run_scene.get("format")
    scene = load_scene_from_args(args, need_depth_ranges=False)  # fusion needs none
    run_pairs = os.path.join(args.depths, "pair.txt")
    if os.path.isfile(run_pairs):  # the sources the run itself used (view selection may have chosen them)
        scene.pairs = read_pair_file(run_pairs)
    return scene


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


def model_threshold(summary: dict, depths_dir: str, default: float) -> float:
    """The photometric threshold recorded for the model that made the maps
    (pva-infer's summary.json, ``model.fusion_conf``), else ``default``."""
    model = summary.get("model", {})
    value = model.get("fusion_conf") if isinstance(model, dict) else None
    if value is None:
        return default
    try:
        return check_fusion_conf(value, "model.fusion_conf")
    except ValueError as e:
        raise InputError(os.path.join(depths_dir, "summary.json"), f"{e}; pass --conf") from None


def run(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    _check_output(args.output)
    for extra in (args.stats,):
        if extra:
            _check_output(extra)
    summary = read_run_summary(args.inputs[-1]) if args.conf is None or len(args.inputs) == 1 else {}
    scene = scene_of(args, summary)
    conf = model_threshold(summary, args.depths, FusionOptions.conf) if args.conf is None else args.conf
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

    # K refers to the camera's image size (the file's, from its header, unless the
    # calibration says otherwise); pixels are decoded only for colours.
    cameras = {}
    for v in depths:
        cam = scene.views[v].camera
        cameras[v] = map_camera(cam, cam.size or image_size(scene.views[v].image_path), depths[v].shape)

    if args.mmp:
        mmp_opt = options_from_args(MMPOptions, args, [*RUN_MMP_FIELDS, "edge_rel"], **{k: getattr(args, k) for k in RUN_FUSION_FIELDS}).for_threshold(conf)
        depths, confs, mstats = mmp_aggregate(cameras, levels, scene.pairs, mmp_opt)
        for k in sorted({s.level for s in mstats}, reverse=True):
            cand = sum(s.candidates for s in mstats if s.level == k)
            rep = sum(s.replaced for s in mstats if s.level == k)
            say(f"MMP level {k + 1} -> {k}: replaced {rep} of {cand} low-confidence pixels")

    opt = options_from_args(
        FusionOptions, args, [*RUN_FUSION_FIELDS, "upsample", "voxel"],
        conf=conf, geo_all_pixels=bool(args.save_masks), keep_masks=bool(args.save_masks), workers=args.threads or available_cpus(),
    )
    points, colors, stats = fuse_depth_maps(
        cameras, depths, confs, lambda v: read_pixels(scene.views[v].image_path), scene.pairs, opt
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
