"""``pva-infer --onnx MODEL.onnx SCENE [-o OUT]``: depth maps (and a fused cloud) for a scene."""
from __future__ import annotations

import argparse
from dataclasses import asdict
import os
import sys
import time

from .cli_support import add_debug_flag, available_cpus, finite, nonneg_int, run_cli
from .errors import InputError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pva-infer", description="Depth and confidence maps for every view of a calibrated scene (no PyTorch).")
    p.add_argument("scene", help="scene folder: MVSNet (images/, cams/, pair.txt), COLMAP (sparse/ + images/) or Middlebury (*_par.txt)")
    p.add_argument("--format", choices=["mvsnet", "colmap", "middlebury"], help="scene layout (default: detected)")
    p.add_argument("--onnx", help="model exported by pva-export (default: the bundled model)")
    p.add_argument("-o", "--output", help="output folder (default: ./<scene name>-pva)")
    p.add_argument("--levels", type=int, default=3, help="pyramid levels, downsampling 2, aggregated by MMP (default 3)")
    p.add_argument("--depth-sampling", choices=["linear", "inverse"], help="hypothesis sampling (default: the model's)")
    p.add_argument("--interval-scale", type=float, default=1.0, help="MVSNet interval scale: interval = file interval * S")
    p.add_argument("--depth-range", type=float, nargs=2, metavar=("MIN", "MAX"), help="every view's depth range (overrides the scene's)")
    p.add_argument("--bbox", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"), help="scene bounding box, for depth ranges the scene lacks")
    p.add_argument("--max-size", type=int, help="cap the longest image side (pixels) before the network")
    p.add_argument("--no-preview", action="store_true", help="do not write OUT/preview/*.png")
    p.add_argument("--provider", default="auto", choices=["auto", "cpu", "cuda", "openvino"], help="onnxruntime execution provider")
    p.add_argument("--threads", type=nonneg_int, default=0, help="network and fusion threads (0: one per CPU)")
    p.add_argument("--no-fusion", action="store_true", help="write depth maps only, no point cloud")
    f = p.add_argument_group("fusion (OUT/fused.ply)")
    f.add_argument("--conf", type=finite, default=None, help="photometric threshold: keep confidence > this (default: the model's calibrated value, else 0.9)")
    f.add_argument("--min-views", type=int, default=3, help="keep pixels consistent in >= this many sources (default 3)")
    f.add_argument("--reproj", type=float, default=1.0, help="geometric check: reprojection error < this, pixels (default 1)")
    f.add_argument("--rel-depth", type=float, default=0.01, help="geometric check: relative depth difference < this (default 0.01)")
    f.add_argument("--max-sources", type=int, help="check at most this many listed sources per view (default all)")
    f.add_argument("--mmp-low", type=float, default=0.5, help="MMP: replace level-k pixels with confidence < this (default 0.5)")
    f.add_argument("--mmp-high", type=float, default=0.9, help="MMP: by level-k+1 pixels with confidence > this (default 0.9)")
    p.add_argument("--overwrite", action="store_true", help="replace outputs that already exist")
    add_debug_flag(p)
    return p


def run(args: argparse.Namespace) -> int:
    from .scene_loader import load_scene
    from .onnx_model import DepthModel
    from .pipeline import InferOptions, infer_scene, write_summary
    from .progress import Progress

    if args.levels < 1:
        raise InputError(None, f"--levels must be >= 1, got {args.levels}")
    if args.interval_scale <= 0:
        raise InputError(None, f"--interval-scale must be > 0, got {args.interval_scale}")
    if args.depth_range and not (0 < args.depth_range[0] < args.depth_range[1]):
        raise InputError(None, f"--depth-range needs 0 < MIN < MAX, got {args.depth_range}")
    if args.bbox and not all(a < b for a, b in zip(args.bbox[:3], args.bbox[3:])):
        raise InputError(None, "--bbox needs X0 < X1, Y0 < Y1 and Z0 < Z1")
    if args.max_size is not None and args.max_size < 32:
        raise InputError(None, f"--max-size must be at least 32, got {args.max_size}")
    t0 = time.perf_counter()
    from .bundled import bundled_model_path

    model = DepthModel(args.onnx or bundled_model_path(), provider=args.provider, threads=args.threads)
    print(f"pva-infer: model {model.path}: {model.info.arch}, N={model.views}, D={','.join(map(str, model.info.depths))}; provider {model.provider}", file=sys.stderr)
    scene = load_scene(
        args.scene,
        args.format,
        depth_range=tuple(args.depth_range) if args.depth_range else None,
        bbox=tuple(args.bbox) if args.bbox else None,
    )
    print(f"pva-infer: scene {args.scene}: {scene.format}, {len(scene.views)} views; " + "; ".join(scene.notes), file=sys.stderr)
    out = args.output or os.path.basename(os.path.normpath(args.scene)) + "-pva"
    options = InferOptions(
        levels=args.levels,
        depth_sampling=args.depth_sampling,
        interval_scale=args.interval_scale,
        max_size=args.max_size,
        overwrite=args.overwrite,
        previews=not args.no_preview,
    )
    refs = scene.reference_ids()
    result = infer_scene(model, scene, out, options, Progress(len(refs)))
    extra = {}
    fused = None
    if not args.no_fusion:
        from pvamvs.fusion.filter_fuse import FusionOptions
        from pvamvs.fusion.mmp import MMPOptions

        from .fuse_step import fuse_result

        try:
            # Fusion fuses one reference view per thread (bench/bench_fusion.py:
            # 1.6x with two threads on 2 CPUs where most pixels are confident).
            fusion = FusionOptions(
                conf=model.info.photometric_threshold(args.conf, FusionOptions.conf),
                min_views=args.min_views,
                reproj=args.reproj,
                rel_depth=args.rel_depth,
                max_sources=args.max_sources,
                workers=args.threads or available_cpus(),
            )
            mmp = MMPOptions(eps_low=args.mmp_low, eps_high=args.mmp_high, reproj=args.reproj, rel_depth=args.rel_depth, min_views=args.min_views, max_sources=args.max_sources)
        except ValueError as e:
            raise InputError(None, str(e)) from None
        t1 = time.perf_counter()
        fused = fuse_result(result, scene, os.path.join(out, "fused.ply"), fusion, mmp, args.max_size)
        extra["fusion"] = {
            "points": fused.points, "path": fused.path, "seconds": time.perf_counter() - t1,
            "mmp_replaced_pixels": fused.mmp_replaced, "nonfinite_depths_dropped": fused.nonfinite_dropped,
            "options": asdict(fusion), "views": fused.views,
        }
    write_summary(os.path.join(out, "summary.json"), model, scene, result, extra)
    secs = [v.seconds for v in result.views]
    per = sum(secs) / len(secs) if secs else 0.0
    print(
        f"pva-infer: {len(result.views)} views in {time.perf_counter() - t0:.1f} s ({per:.2f} s/view), "
        f"{len(result.resumed)} resumed from an earlier run, {len(result.skipped)} skipped; "
        f"wrote {out}/depth_est, confidence, cams, preview, summary.json",
        file=sys.stderr,
    )
    if fused is not None:
        mmp = f", MMP replaced {fused.mmp_replaced} pixels" if fused.mmp_replaced is not None else ""
        dropped = f", dropped {fused.nonfinite_dropped} non-finite depths" if fused.nonfinite_dropped else ""
        print(f"pva-infer: fused {fused.points} points into {fused.path} (confidence > {fusion.conf:g}){mmp}{dropped}", file=sys.stderr)
    for v in result.views:
        if v.note:
            print(f"pva-infer: view {v.ref}: {v.note}", file=sys.stderr)
    for ref, why in result.skipped.items():
        print(f"pva-infer: view {ref} skipped: {why}", file=sys.stderr)
    return 0


def main(argv=None) -> int:
    return run_cli("pva-infer", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
