"""What fp16 changes: an fp32 model and its fp16 copy on the same synthetic scenes.

    python bench/bench_fp16.py --fp16 B16.onnx              # the bundled model and its fp16 export, seeds 100100-100102
    python bench/bench_fp16.py --onnx M.onnx --seeds 100100 --provider cuda

Converts ``--onnx`` (default: the bundled model) with ``pva-export M.onnx
--precision fp16``'s library path unless ``--fp16`` names a converted file (a graph
that keeps its loops, as the bundled one does, converts only from its checkpoint:
``pva-export CKPT --precision fp16``), then
runs ``pva-demo``'s path (10 views of 320x256, 3 levels, the model's fusion
threshold) with each model on each seed. Prints, per seed and over all: the
median and 90th percentile of |d16 - d32| / d32 over every level-0 depth pixel,
the share of pixels changed by more than 1%, and both clouds' F-scores. On the
CPU provider, onnxruntime runs the float16 nodes it has no float16 kernel for in
float32 (it inserts the casts), so the CPU figures are float16 storage and
rounding between nodes; a GPU computes the float16 nodes in float16 (cuDNN
accumulating in float32). Nothing is asserted.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import fmt_table  # noqa: E402


def run_demo(model_path: str, seed: int, out: str, provider: str) -> tuple[dict, dict]:
    from pvamvs.pipeline.demo import run_demo as demo
    from pvamvs.pipeline.options import DemoOptions, ReconstructOptions
    from pvamvs.runtime.onnx_model import DepthModel

    model = DepthModel(model_path, provider=provider)
    summary = demo(out, DemoOptions(seed=seed, report=False), model, ReconstructOptions(report=False))
    from pvamvs.core.pfm import read_pfm

    folder = os.path.join(out, "reconstruction", "depth_est")
    depths = {name: read_pfm(os.path.join(folder, name)) for name in sorted(os.listdir(folder))}
    return summary, depths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", help="fp32 model (default: the bundled one)")
    p.add_argument("--fp16", help="its fp16 copy (default: converted here)")
    p.add_argument("--seeds", default="100100,100101,100102", help="pva-demo seeds (keep >= 100000)")
    p.add_argument("--provider", default="cpu")
    p.add_argument("--keep", help="write the demos under this folder (default: a temporary one)")
    args = p.parse_args(argv)
    from pvamvs.runtime.bundled import bundled_model_path

    fp32 = args.onnx or bundled_model_path()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or tmp
        fp16 = args.fp16
        if not fp16:
            from pvamvs.export.onnx_export import convert_onnx_to_fp16

            fp16 = os.path.join(tmp, "model-fp16.onnx")
            try:
                convert_onnx_to_fp16(fp32, fp16)
            except ValueError as e:  # a graph with loops: the conversion needs the checkpoint
                print(f"bench_fp16.py: error: {fp32}: {e}; then pass it as --fp16", file=sys.stderr)
                return 2
        rows, all_rel = [], []
        for seed in (int(s) for s in args.seeds.split(",")):
            s32, d32 = run_demo(fp32, seed, os.path.join(root, f"fp32-{seed}"), args.provider)
            s16, d16 = run_demo(fp16, seed, os.path.join(root, f"fp16-{seed}"), args.provider)
            rel = np.concatenate([(np.abs(d16[k] - d32[k]) / np.maximum(np.abs(d32[k]), 1e-12)).ravel() for k in d32])
            all_rel.append(rel)
            f32, f16 = (s["cloud"]["fscore"] if s.get("cloud") else 0.0 for s in (s32, s16))
            rows.append([str(seed), f"{np.median(rel):.2e}", f"{np.percentile(rel, 90):.2e}", f"{np.mean(rel > 0.01):.2%}",
                         f"{f32:.4f}", f"{f16:.4f}", f"{f16 - f32:+.4f}", f"{s32['seconds']['reconstruct']:.1f} / {s16['seconds']['reconstruct']:.1f}"])
        rel = np.concatenate(all_rel)
        rows.append(["all", f"{np.median(rel):.2e}", f"{np.percentile(rel, 90):.2e}", f"{np.mean(rel > 0.01):.2%}", "", "", "", ""])
    print(f"fp32 {fp32}\nfp16 {args.fp16 or 'converted from it'}; provider {args.provider}")
    print(fmt_table(["seed", "median rel", "p90 rel", "> 1%", "F fp32", "F fp16", "change", "s fp32 / fp16"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
