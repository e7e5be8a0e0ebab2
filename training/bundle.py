"""Export a trained checkpoint as the bundled default model and record how it was made.

    python training/bundle.py CKPT [--seeds 100100,100101,100102]

Writes ``runtime/data/default.onnx`` and ``runtime/data/default.json`` (the
checkpoint's epoch, config and validation numbers, the training command, and
pva-demo's scores on each seed, run with the exported model).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import torch

from pvamvs.export.onnx_export import export_onnx, sha256_of
from pvamvs.models.checkpoint import load_checkpoint

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(REPO, "runtime", "data")


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("checkpoint")
    p.add_argument("--seeds", default="100100,100101,100102")
    args = p.parse_args()
    net, cfg, ckpt = load_checkpoint(args.checkpoint)
    os.makedirs(DATA, exist_ok=True)
    out = os.path.join(DATA, "default.onnx")
    info, checks = export_onnx(net, out, cfg.views, cfg.depths, source_sha256=sha256_of(args.checkpoint))
    demos = {}
    for seed in [int(s) for s in args.seeds.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run(["pva-demo", "--onnx", out, "-o", tmp, "--seed", str(seed), "--overwrite"], check=True)
            with open(os.path.join(tmp, "summary.json")) as f:
                s = json.load(f)
        c = s["cloud"] or {}
        demos[seed] = {"fscore": c.get("fscore", 0.0), "precision": c.get("precision"), "recall": c.get("recall"),
                       "accuracy": c.get("accuracy"), "completeness": c.get("completeness"), "points": s["points"],
                       "depth_median_relative_error": s["depth_median_relative_error"], "tau": s["tau"]}
    first = demos[min(demos)]
    record = {
        "checkpoint_sha256": info.source_sha256,
        "epoch": ckpt.get("epoch"),
        "config": cfg.to_dict(),
        "validation": ckpt.get("val"),
        "training_command": open(os.path.join(REPO, "training", "run1.sh")).read().split("exec ", 1)[-1].strip(),
        "torch": torch.__version__,
        "demo": {"seed": min(demos), **first},
        "demo_seeds": demos,
    }
    with open(os.path.join(DATA, "default.json"), "w") as f:
        json.dump(record, f, indent=1)
    json.dump(record, sys.stdout, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
