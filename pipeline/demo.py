"""The demo: the whole pipeline on a generated scene with the bundled model, scored.

Generates a seeded synthetic scene (views with exact depth, never used in
training), runs pva-infer's pipeline with the model shipped in the package,
fuses the cloud, and scores it against the scene's ground truth: accuracy,
completeness and F-score at tau = 0.5% of the median scene depth, and the
level-0 depth maps' relative error. No torch.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from typing import Callable

import numpy as np

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.errors import InputError
from pvamvs.core.progress import Progress
from pvamvs.pipeline.options import DemoOptions, ReconstructOptions
from pvamvs.pipeline.reconstruction import reconstruct
from pvamvs.pipeline.report import write_evaluation, write_report
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene_loader import load_scene
from pvamvs.synthetic.generate import generate_scene

TAU_FRACTION = 0.005


def gt_at_map(gt: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Ground truth sampled on a depth map's pixels: map pixel (x, y) sees the ray
    of image pixel (x * W / w, y * H / h) (see runtime.pyramid)."""
    ys = np.round(np.arange(shape[0]) * gt.shape[0] / shape[0]).astype(int)
    xs = np.round(np.arange(shape[1]) * gt.shape[1] / shape[1]).astype(int)
    return gt[np.ix_(ys, xs)]


def score(scene_dir: str, result, points: np.ndarray) -> dict:
    """Cloud and level-0 depth-map metrics against the generated ground truth;
    ``"curve"``: precision/recall/F-score against the distance threshold, ``"views"``:
    each view's median relative depth error."""
    from pvamvs.evaluation import cloud_metrics, combine_depth_errors, curve_thresholds, depth_map_errors
    from pvamvs.synthetic.ground_truth import gt_points, median_scene_depth, read_scene_depths

    cams, depths = read_scene_depths(scene_dir)
    tau = TAU_FRACTION * median_scene_depth(depths)
    cloud = curve = None
    if len(points):
        cloud = cloud_metrics(points, gt_points(cams, depths, step=4), tau=tau, max_dist=20 * tau, thresholds=curve_thresholds(tau))
        curve = cloud.pop("curve")
    per_view, rel, view_rel = [], [], {}
    for v, (depth, _, _) in sorted(result.maps[0].items()):
        gt = gt_at_map(depths[v], depth.shape)
        per_view.append(depth_map_errors(depth, gt, tau))
        valid = gt > 0
        rel.append(np.abs(depth[valid] - gt[valid]) / gt[valid])
        view_rel[v] = float(np.nanmedian(rel[-1])) if rel[-1].size else None
    rel_all = np.concatenate(rel) if rel else np.zeros(0)
    return {
        "tau": tau,
        "cloud": cloud,
        "curve": curve,
        "views": view_rel,
        "depth_maps": combine_depth_errors(per_view),
        "depth_median_relative_error": float(np.median(rel_all)) if rel_all.size else None,
    }


def run_demo(out: str, demo: DemoOptions, model: DepthModel, options: ReconstructOptions, say: Callable[[str], None] = lambda _: None) -> dict:
    """Generate the scene under ``OUT/scene``, reconstruct it under
    ``OUT/reconstruction`` with :func:`reconstruct`, score it; ``OUT/summary.json``."""
    t0 = time.perf_counter()
    out = os.path.abspath(out)
    scene_dir = os.path.join(out, "scene")
    if os.path.exists(os.path.join(out, "summary.json")) and not demo.overwrite:
        raise InputError(out, "an earlier demo is there; pass --overwrite or choose another -o")
    say(f"generating scene seed {demo.seed} ({demo.mix} mix, {demo.rig} rig): {demo.views} views at {demo.size[0]}x{demo.size[1]}")
    # The cam files' range is split into the model's D intervals, so either sampling covers it.
    generate_scene(scene_dir, demo.seed, n_views=demo.views, size=demo.size, rig=demo.rig, mix=demo.mix, depth_num=model.info.depths[0], overwrite=True)
    t_gen = time.perf_counter() - t0
    scene = load_scene(scene_dir)
    rec_dir = os.path.join(out, "reconstruction")
    options = dataclasses.replace(options, infer=dataclasses.replace(options.infer, overwrite=True), fuse=True)
    options = dataclasses.replace(options, report=False)  # the demo's report, with the scores, is OUT/report.html
    t1 = time.perf_counter()
    rec = reconstruct(model, scene, rec_dir, options, Progress(len(scene.reference_ids())))
    t_run = time.perf_counter() - t1
    metrics = score(scene_dir, rec.result, rec.points)
    curve, view_errors = metrics.pop("curve"), metrics.pop("views")
    summary = {"seed": demo.seed, "mix": demo.mix, "rig": demo.rig, "views": demo.views, "size": list(demo.size), "model": model.path, "provider": model.provider,
               "points": rec.fused.points, "fusion_conf": rec.fusion_options.conf, "seconds": {"generate": t_gen, "reconstruct": t_run}, **metrics}
    write_evaluation(rec_dir, {
        "source": "pva-demo", "gt": "the generated scene's exact depth maps (scene/)", "tau": metrics["tau"], "max_dist": 20 * metrics["tau"],
        "note": f"tau = {TAU_FRACTION:.1%} of the median scene depth; distances capped at 20 tau in accuracy and completeness.",
        "metrics": metrics["cloud"], "curve": curve, "views": view_errors,
        "depth_median_relative_error": metrics["depth_median_relative_error"],
    })
    write_bytes_atomic(os.path.join(out, "summary.json"), (json.dumps(summary, indent=1) + "\n").encode())
    summary["reconstruction"] = rec_dir
    if demo.report:
        summary["report"] = write_report(out)
    return summary
