"""Score a checkpoint on held-out synthetic scenes: level-0 depth error and fused-cloud F-score.

    python training/evaluate_synthetic.py CKPT SCENES_ROOT [--list val.txt] [--conf 0.9] [--json out.json]

Per scene: the torch model infers every view (full image, N and D from the
checkpoint's config), depth maps are fused with ``pvamvs.fusion`` (its default
MVSNet thresholds unless overridden), and the cloud is scored against the
scene's ground-truth points (``pvamvs.synthetic.gt_points``, step 4 = the
depth maps' own rays) at tau = 0.5% of the median scene depth.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import torch

from pvamvs.core.mvsnet_files import read_pair_file
from pvamvs.evaluation.pointcloud import cloud_metrics
from pvamvs.fusion.filter_fuse import FusionOptions, fuse_depth_maps
from pvamvs.models.checkpoint import load_checkpoint
from pvamvs.models.datasets import SyntheticDataset, read_list
from pvamvs.models.train import depth_errors, network_inputs, summarise
from pvamvs.synthetic import gt_points, median_scene_depth, read_scene_depths


@torch.no_grad()
def evaluate_scene(model, config, scene_dir: str, fusion: FusionOptions, tau_fraction: float) -> dict:
    ds = SyntheticDataset(scene_dir, scenes=[scene_dir], n_views=config.views, depth_num=config.depths[0], depth_sampling=config.depth_sampling)
    pairs = read_pair_file(os.path.join(scene_dir, "pair.txt"))
    cams, gt_depths = read_scene_depths(scene_dir)
    refs = sorted(pairs)
    depths, confs, map_cams, parts = {}, {}, {}, []
    for i, ref in enumerate(refs):
        s = ds[i]
        batch = {k: torch.from_numpy(v)[None] for k, v in s.items()}
        out = model(*network_inputs(batch))
        depths[ref] = out["depth"][0].numpy()
        confs[ref] = out["confidence"][0].numpy()
        map_cams[ref] = cams[ref].scaled(0.25)
        parts.append(depth_errors(out["depth"], batch["depth"], batch["mask"]))
    points, _, _ = fuse_depth_maps(map_cams, depths, confs, None, {r: pairs[r] for r in refs}, fusion)
    median = median_scene_depth(gt_depths)
    tau = tau_fraction * median
    gt = gt_points(cams, gt_depths, step=4)
    cloud = cloud_metrics(points, gt, tau, 20 * tau) if len(points) else {"fscore": 0.0, "precision": 0.0, "recall": 0.0}
    return {"scene": os.path.basename(scene_dir), "depth": summarise(parts), "cloud": cloud, "tau": tau, "median_depth": median}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("root")
    p.add_argument("--list", default=None, help="list file (default ROOT/val.txt)")
    p.add_argument("--conf", type=float, default=FusionOptions.conf)
    p.add_argument("--min-views", type=int, default=FusionOptions.min_views)
    p.add_argument("--tau", type=float, default=0.005, help="tau as a fraction of the median scene depth")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    model, config, _ = load_checkpoint(args.checkpoint)
    names = read_list(args.list or os.path.join(args.root, "val.txt"))
    fusion = FusionOptions(conf=args.conf, min_views=args.min_views)
    results = []
    for name in names:
        t0 = time.perf_counter()
        r = evaluate_scene(model, config, os.path.join(args.root, name), fusion, args.tau)
        results.append(r)
        d, c = r["depth"], r["cloud"]
        print(f"{name}: median rel {d['median_rel']:.3%}, within 1% {d['within_1pct']:.1%}; "
              f"F {c['fscore']:.3f} (P {c['precision']:.3f}, R {c['recall']:.3f}) at tau {r['tau']:.4g} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    mean = lambda f: float(np.mean([f(r) for r in results]))  # noqa: E731
    summary = {
        "checkpoint": args.checkpoint,
        "scenes": len(results),
        "median_rel_mean": mean(lambda r: r["depth"]["median_rel"]),
        "within_1pct_mean": mean(lambda r: r["depth"]["within_1pct"]),
        "fscore_mean": mean(lambda r: r["cloud"]["fscore"]),
        "precision_mean": mean(lambda r: r["cloud"]["precision"]),
        "recall_mean": mean(lambda r: r["cloud"]["recall"]),
        "fusion": {"conf": args.conf, "min_views": args.min_views},
        "tau_fraction": args.tau,
    }
    print(json.dumps(summary, indent=1))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"summary": summary, "scenes": results}, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
