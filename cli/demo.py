"""``pva-demo [-o DIR]``: the whole pipeline on a generated scene with the bundled model, scored.

Generates a seeded synthetic scene (views with exact depth, never used in
training), runs :func:`pvamvs.pipeline.reconstruct` with the model shipped in the
package, and scores the cloud against the scene's ground truth: accuracy,
completeness and F-score at tau = 0.5% of the median scene depth, and the
level-0 depth maps' relative error. No torch.
"""
from __future__ import annotations

import argparse
import sys
import time

from pvamvs.core.cli_support import add_debug_flag, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.options import add_option_flags, options_from_args
from pvamvs.fusion.mmp import MMPOptions
from pvamvs.pipeline.options import RUN_MMP_FIELDS, DemoOptions, InferOptions, ReconstructOptions


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pva-demo", description="Reconstruct a generated scene with the bundled model and score it.")
    p.add_argument("-o", "--output", default="pva-demo", help="output folder (default ./pva-demo)")
    add_option_flags(p, DemoOptions, ["seed", "views", "size"])
    add_option_flags(p, DemoOptions, ["mix", "rig"])
    add_option_flags(p, InferOptions, ["levels"])
    p.add_argument("--onnx", help="model to use instead of the bundled one")
    add_option_flags(p, ReconstructOptions, ["conf", "threads"])
    add_option_flags(p, MMPOptions, RUN_MMP_FIELDS)
    p.add_argument("--no-report", action="store_true", help="do not write OUT/report.html (cloud in 3D, maps, scores)")
    add_option_flags(p, DemoOptions, ["overwrite"])
    add_debug_flag(p)
    return p


def say(text: str) -> None:
    print(f"pva-demo: {text}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from pvamvs.pipeline.demo import run_demo
    from pvamvs.runtime.bundled import bundled_model_path
    from pvamvs.runtime.onnx_model import DepthModel

    try:
        demo = options_from_args(DemoOptions, args, report=not args.no_report)
        options = ReconstructOptions(
            infer=InferOptions(levels=args.levels), mmp=options_from_args(MMPOptions, args, RUN_MMP_FIELDS), conf=args.conf, threads=args.threads
        )
    except ValueError as e:
        raise InputError(None, str(e)) from None
    t0 = time.perf_counter()
    model = DepthModel(args.onnx or bundled_model_path(), threads=args.threads)
    say(f"model {model.describe()}")
    s = run_demo(args.output, demo, model, options, say)
    c = s["cloud"] or {}
    rec_dir = s["reconstruction"]
    say(f"{s['points']} points (confidence > {s['fusion_conf']:g}) in {rec_dir}/fused.ply; previews in {rec_dir}/preview/")
    print(f"pva-demo: tau = {s['tau']:.4g} (0.5% of the median scene depth)")
    if c:
        print(f"  accuracy {c['accuracy']:.4g}  completeness {c['completeness']:.4g}  overall {c['overall']:.4g}")
        print(f"  precision {c['precision']:.3f}  recall {c['recall']:.3f}  F-score {c['fscore']:.3f}")
    else:
        print("  no points were fused: recall 0, F-score 0.000")
    print(f"  level-0 depth maps: median relative error {s['depth_median_relative_error']:.4f}")
    if s.get("report") is not None:
        r = s["report"]
        say(f"report {r.path} ({r.bytes / 1e6:.1f} MB, {r.seconds:.1f} s): open it in a browser")
    secs = s["seconds"]
    say(f"done in {time.perf_counter() - t0:.1f} s (scene {secs['generate']:.1f} s, reconstruction {secs['reconstruct']:.1f} s)")
    return 0


def main(argv=None) -> int:
    return run_cli("pva-demo", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
