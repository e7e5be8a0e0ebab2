"""Export a trained checkpoint as the bundled default model and record how it was made.

    python training/bundle.py CKPT [--views 5] [--depths 192] [--fusion-conf 0.5] [--seeds 100100,...] [--holdout-seeds 100110,...]

Writes ``runtime/data/default.onnx`` and ``runtime/data/default.json`` (the
checkpoint's epoch, config and validation numbers, the training commands, and
pva-demo's scores, run with the exported model: each ``--seeds`` scene of the
``demo`` mix, and each ``--holdout-seeds`` scene of the ``holdout`` mix with both
rigs, arc and walk-through).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import torch

from pvamvs.core.digest import file_sha256 as sha256_of
from pvamvs.export.onnx_export import export_onnx
from pvamvs.models.checkpoint import load_checkpoint

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(REPO, "runtime", "data")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("checkpoint")
    p.add_argument("--seeds", default="100100,100101,100102,100106,100107,100108")
    p.add_argument("--holdout-seeds", default="100110,100111,100112")
    p.add_argument("--views", type=int, help="N of the exported model (default: the checkpoint's)")
    p.add_argument("--depths", help="D of the exported model (default: the checkpoint's)")
    p.add_argument("--runs", default="run1.sh,run2.sh", help="training/ scripts that made the checkpoint, in order")
    p.add_argument("--fusion-conf", type=float, help="photometric threshold chosen by training/calibrate_conf.py (pva.fusion_conf)")
    args = p.parse_args()
    net, cfg, ckpt = load_checkpoint(args.checkpoint)
    os.makedirs(DATA, exist_ok=True)
    out = os.path.join(DATA, "default.onnx")
    views = args.views or cfg.views
    depths = tuple(int(d) for d in args.depths.split(",")) if args.depths else cfg.depths
    info, checks = export_onnx(net, out, views, depths, source_sha256=sha256_of(args.checkpoint), fusion_conf=args.fusion_conf)

    def demo(seed: int, *extra: str) -> dict:
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run(["pva-demo", "--onnx", out, "-o", tmp, "--seed", str(seed), "--overwrite", *extra], check=True)
            with open(os.path.join(tmp, "summary.json")) as f:
                s = json.load(f)
        c = s["cloud"] or {}
        return {"fscore": c.get("fscore", 0.0), "precision": c.get("precision"), "recall": c.get("recall"),
                "accuracy": c.get("accuracy"), "completeness": c.get("completeness"), "points": s["points"],
                "depth_median_relative_error": s["depth_median_relative_error"], "tau": s["tau"]}

    demos = {seed: demo(seed) for seed in (int(s) for s in args.seeds.split(","))}
    holdout = {
        f"{seed} {rig}": demo(seed, "--mix", "holdout", "--rig", rig)
        for seed in (int(s) for s in args.holdout_seeds.split(",") if s)
        for rig in ("arc", "walk")
    }
    first = demos[min(demos)]
    record = {
        "checkpoint_sha256": info.source_sha256,
        "epoch": ckpt.get("epoch"),
        "config": cfg.to_dict(),
        "validation": ckpt.get("val"),
        "exported": {"views": views, "depths": list(depths), "fusion_conf": args.fusion_conf},
        "training_commands": [
            open(os.path.join(REPO, "training", name)).read().split("exec ", 1)[-1].strip() for name in args.runs.split(",")
        ],
        "torch": torch.__version__,
        "demo": {"seed": min(demos), **first},
        "demo_seeds": demos,
        "holdout": holdout,
    }
    with open(os.path.join(DATA, "default.json"), "w") as f:
        json.dump(record, f, indent=1)
    json.dump(record, sys.stdout, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
