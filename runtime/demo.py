"""``pva-demo [-o DIR]``: the whole pipeline on a generated scene with the bundled model.

Generates a seeded synthetic scene (views with exact depth, never used in
training), runs pva-infer's pipeline with the model shipped in the package,
fuses the cloud, and scores it against the scene's ground truth: accuracy,
completeness and F-score at tau = 0.5% of the median scene depth, and the
level-0 depth maps' relative error. No torch.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from ..synthetic import MIXES, RIGS
from .bundled import bundled_model_path
from .cli_support import add_debug_flag, available_cpus, finite, nonneg_int, run_cli
from .errors import InputError

DEMO_SEED = 100100  # seeds >= 100000 are never used for training (training/README.md)
TAU_FRACTION = 0.005


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pva-demo", description="Reconstruct a generated scene with the bundled model and score it.")
    p.add_argument("-o", "--output", default="pva-demo", help="output folder (default ./pva-demo)")
    p.add_argument("--seed", type=int, default=DEMO_SEED, help=f"scene seed (default {DEMO_SEED}; keep >= 100000)")
    p.add_argument("--views", type=int, default=10, help="views in the scene (default 10)")
    p.add_argument("--size", default="320x256", help="image size WxH (default 320x256)")
    p.add_argument("--mix", choices=sorted(MIXES), default="demo", help="object mix of the scene (default demo; none of them is seen in training at seeds >= 100000)")
    p.add_argument("--rig", choices=RIGS, default="arc", help="camera rig: object-centred arc (DTU-like) or walk-through (default arc)")
    p.add_argument("--levels", type=int, default=3, help="pyramid levels (default 3)")
    p.add_argument("--onnx", help="model to use instead of the bundled one")
    p.add_argument("--conf", type=finite, default=None, help="fusion's photometric threshold (default: the model's calibrated value, else 0.9)")
    p.add_argument("--threads", type=nonneg_int, default=0, help="network and fusion threads (0: one per CPU)")
    p.add_argument("--overwrite", action="store_true", help="replace an earlier demo in the output folder")
    add_debug_flag(p)
    return p


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(None, f"--size takes WxH, e.g. 320x256, got {text!r}") from None
    if w < 64 or h < 64:
        raise InputError(None, f"--size must be at least 64x64, got {text}")
    return w, h


def gt_at_map(gt: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Ground truth sampled on a depth map's pixels: map pixel (x, y) sees the ray
    of image pixel (x * W / w, y * H / h) (see runtime.pyramid)."""
    ys = np.round(np.arange(shape[0]) * gt.shape[0] / shape[0]).astype(int)
    xs = np.round(np.arange(shape[1]) * gt.shape[1] / shape[1]).astype(int)
    return gt[np.ix_(ys, xs)]


def score(scene_dir: str, result, points: np.ndarray) -> dict:
    """Cloud and level-0 depth-map metrics against the generated ground truth."""
    from pvamvs.evaluation import cloud_metrics, combine_depth_errors, depth_map_errors
    from pvamvs.synthetic.ground_truth import gt_points, median_scene_depth, read_scene_depths

    cams, depths = read_scene_depths(scene_dir)
    tau = TAU_FRACTION * median_scene_depth(depths)
    cloud = cloud_metrics(points, gt_points(cams, depths, step=4), tau=tau, max_dist=20 * tau) if len(points) else None
    per_view, rel = [], []
    for v, (depth, _, _) in sorted(result.maps[0].items()):
        gt = gt_at_map(depths[v], depth.shape)
        per_view.append(depth_map_errors(depth, gt, tau))
        valid = gt > 0
        rel.append(np.abs(depth[valid] - gt[valid]) / gt[valid])
    rel_all = np.concatenate(rel) if rel else np.zeros(0)
    return {
        "tau": tau,
        "cloud": cloud,
        "depth_maps": combine_depth_errors(per_view),
        "depth_median_relative_error": float(np.median(rel_all)) if rel_all.size else None,
    }


def run(args: argparse.Namespace) -> int:
    from pvamvs.fusion.filter_fuse import FusionOptions
    from pvamvs.synthetic.generate import generate_scene

    from .atomic import write_bytes_atomic
    from .fuse_step import fuse_result
    from .onnx_model import DepthModel
    from .pipeline import InferOptions, infer_scene
    from .progress import Progress
    from .scene_loader import load_scene

    size = _size(args.size)
    if args.views < 3:
        raise InputError(None, f"--views must be at least 3, got {args.views}")
    t0 = time.perf_counter()
    model = DepthModel(args.onnx or bundled_model_path(), threads=args.threads)
    out = os.path.abspath(args.output)
    scene_dir = os.path.join(out, "scene")
    if os.path.exists(os.path.join(out, "summary.json")) and not args.overwrite:
        raise InputError(out, "an earlier demo is there; pass --overwrite or choose another -o")
    print(f"pva-demo: generating scene seed {args.seed} ({args.mix} mix, {args.rig} rig): {args.views} views at {size[0]}x{size[1]}", file=sys.stderr)
    # The cam files' range is split into the model's D intervals, so either sampling covers it.
    generate_scene(scene_dir, args.seed, n_views=args.views, size=size, rig=args.rig, mix=args.mix, depth_num=model.info.depths[0], overwrite=True)
    t_gen = time.perf_counter() - t0
    scene = load_scene(scene_dir)
    print(f"pva-demo: model {model.path}: {model.info.arch}, N={model.views}, D={','.join(map(str, model.info.depths))}; provider {model.provider}", file=sys.stderr)
    options = InferOptions(levels=args.levels, overwrite=True)
    rec_dir = os.path.join(out, "reconstruction")
    t1 = time.perf_counter()
    result = infer_scene(model, scene, rec_dir, options, Progress(len(scene.reference_ids())))
    conf = model.info.photometric_threshold(args.conf, FusionOptions.conf)
    try:
        fusion = FusionOptions(conf=conf, workers=args.threads or available_cpus())  # as pva-infer
    except ValueError as e:
        raise InputError(None, str(e)) from None
    report = fuse_result(result, scene, os.path.join(rec_dir, "fused.ply"), fusion)
    t_run = time.perf_counter() - t1
    metrics = score(scene_dir, result, report.xyz)
    summary = {"seed": args.seed, "mix": args.mix, "rig": args.rig, "views": args.views, "size": list(size), "model": model.path, "provider": model.provider,
               "points": report.points, "fusion_conf": conf, "seconds": {"generate": t_gen, "reconstruct": t_run}, **metrics}
    write_bytes_atomic(os.path.join(out, "summary.json"), (json.dumps(summary, indent=1) + "\n").encode())
    c = metrics["cloud"] or {}
    print(f"pva-demo: {report.points} points (confidence > {conf:g}) in {rec_dir}/fused.ply; previews in {rec_dir}/preview/", file=sys.stderr)
    print(f"pva-demo: tau = {metrics['tau']:.4g} (0.5% of the median scene depth)")
    if c:
        print(f"  accuracy {c['accuracy']:.4g}  completeness {c['completeness']:.4g}  overall {c['overall']:.4g}")
        print(f"  precision {c['precision']:.3f}  recall {c['recall']:.3f}  F-score {c['fscore']:.3f}")
    else:
        print("  no points were fused: recall 0, F-score 0.000")
    print(f"  level-0 depth maps: median relative error {metrics['depth_median_relative_error']:.4f}")
    print(f"pva-demo: done in {time.perf_counter() - t0:.1f} s (scene {t_gen:.1f} s, reconstruction {t_run:.1f} s)", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_cli("pva-demo", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
