"""Export a trained checkpoint as the bundled default model and record how it was made.

    python training/bundle.py CKPT [--views 5] [--depths 192] [--fusion-conf 0.5] [--seeds 100100,...] [--holdout-seeds 100110,...]
        [--temple SCENE --bbox X0 Y0 Z0 X1 Y1 Z1] [--tolerance F] [--force]

Writes ``runtime/data/default.onnx`` and ``runtime/data/default.json`` (the
checkpoint's epoch, config and validation numbers, the training commands, and
pva-demo's scores, run with the exported model: each ``--seeds`` scene of the
``demo`` mix, and each ``--holdout-seeds`` scene of the ``holdout`` mix with both
rigs, arc and walk-through).

The bundled model is replaced only when the new one passes ``training/against_bundled.py``'s
rule on the cases both records hold (no scene lower by more than ``--tolerance``, the mean
not lower, better on the mean or, with ``--temple``, on that real scene); otherwise nothing
is written and the exit status is 1. ``--force`` replaces it regardless (a first model, or
new cases).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile

import torch
from against_bundled import TOLERANCE, Case, demo_scores, passes, recorded_cases, temple_count

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.cli_support import nonneg_float
from pvamvs.core.digest import file_sha256 as sha256_of
from pvamvs.export.onnx_export import export_onnx
from pvamvs.models.checkpoint import load_checkpoint

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(REPO, "runtime", "data")


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("checkpoint")
    p.add_argument("--seeds", default="100100,100101,100102,100106,100107,100108")
    p.add_argument("--holdout-seeds", default="100110,100111,100112")
    p.add_argument("--views", type=int, help="N of the exported model (default: the checkpoint's)")
    p.add_argument("--depths", help="D of the exported model (default: the checkpoint's)")
    p.add_argument("--runs", default="run1.sh,run2.sh", help="training/ scripts that made the checkpoint, in order")
    p.add_argument("--fusion-conf", type=float, help="photometric threshold chosen by training/calibrate_conf.py (pva.fusion_conf)")
    p.add_argument("--temple", help="a real scene on which the new model must keep at least the bundled model's points and share near the box")
    p.add_argument("--bbox", type=float, nargs=6, help="--temple's object box")
    p.add_argument("--tolerance", type=nonneg_float, default=TOLERANCE, help=f"against_bundled.py's: how far below its recorded F a scene may fall (default {TOLERANCE})")
    p.add_argument("--data-dir", default=DATA, help="the folder of default.onnx and default.json (default runtime/data)")
    p.add_argument("--force", action="store_true", help="replace the bundled model even where it does not pass the rule")
    args = p.parse_args(argv)
    net, cfg, ckpt = load_checkpoint(args.checkpoint)
    os.makedirs(args.data_dir, exist_ok=True)
    final = os.path.join(args.data_dir, "default.onnx")
    staging = tempfile.mkdtemp(dir=args.data_dir, prefix=".bundle-")
    try:
        return bundle(args, net, cfg, ckpt, os.path.join(staging, "default.onnx"), final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def bundle(args, net, cfg, ckpt, out: str, final: str) -> int:
    views = args.views or cfg.views
    depths = tuple(int(d) for d in args.depths.split(",")) if args.depths else cfg.depths
    info, checks = export_onnx(net, out, views, depths, source_sha256=sha256_of(args.checkpoint), fusion_conf=args.fusion_conf)
    demos = {seed: demo_scores(out, Case(seed, "demo", "arc")) for seed in (int(s) for s in args.seeds.split(","))}
    holdout = {
        f"{seed} {rig}": demo_scores(out, Case(seed, "holdout", rig))
        for seed in (int(s) for s in args.holdout_seeds.split(",") if s)
        for rig in ("arc", "walk")
    }
    record_path = os.path.join(args.data_dir, "default.json")
    if not args.force and os.path.exists(record_path):
        with open(record_path) as f:
            old = json.load(f)
        old_f = {case.key: f for case, f in recorded_cases(old)}
        new_f = {str(k): v["fscore"] for k, v in {**demos, **holdout}.items()}
        pairs = [(new_f[k], old_f[k]) for k in new_f if k in old_f]
        temple = (temple_count(out, args.temple, args.bbox), temple_count(final, args.temple, args.bbox)) if args.temple else None
        if not passes(pairs, temple, args.tolerance):
            lower = [k for k in new_f if k in old_f and new_f[k] < old_f[k] - args.tolerance]
            mean = sum(n - o for n, o in pairs) / len(pairs) if pairs else 0.0
            on_temple = "" if temple is None else "; temple: {} points, {:.2%} near the box against {} points, {:.2%}".format(*temple[0], *temple[1])
            print(f"bundle.py: does not pass the re-bundling rule (F lower by more than {args.tolerance} on: {', '.join(lower) or 'none'}; mean change {mean:+.4f}{on_temple}); "
                  f"{args.data_dir} unchanged (--force replaces it anyway)", file=sys.stderr)
            return 1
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
    os.replace(out, final)
    write_bytes_atomic(record_path, json.dumps(record, indent=1).encode())
    json.dump(record, sys.stdout, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
