"""``pva-infer --onnx MODEL.onnx SCENE [-o OUT]``: depth maps (and a fused cloud) for a scene."""
from __future__ import annotations

import argparse
import os
import sys

from pvamvs.cli.scene_args import add_scene_flags, load_scene_from_args
from pvamvs.core.cli_support import add_debug_flag, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.options import add_option_flags, options_from_args
from pvamvs.fusion.filter_fuse import FusionOptions
from pvamvs.fusion.mmp import MMPOptions
from pvamvs.pipeline.options import RUN_FUSION_FIELDS, RUN_MMP_FIELDS, ClusterOptions, InferOptions, ReconstructOptions
from pvamvs.runtime.graph_choice import GRAPH_CHOICES
from pvamvs.runtime.providers import PROVIDERS

# per-view notes printed at the end; the rest are counted (all of them are in summary.json)
NOTES_SHOWN = 3


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pva-infer", description="Depth and confidence maps for every view of a calibrated scene (no PyTorch).")
    p.add_argument("scene", help="scene folder: MVSNet (images/, cams/, pair.txt), COLMAP (sparse/ + images/) or Middlebury (*_par.txt)")
    add_scene_flags(p)
    p.add_argument("--onnx", help="model exported by pva-export (default: the bundled model)")
    p.add_argument("-o", "--output", help="output folder (default: ./<scene name>-pva)")
    add_option_flags(p, InferOptions, ["levels", "depth_sampling", "interval_scale", "min_source_score", "max_size", "orient"])
    p.add_argument("--no-preview", action="store_true", help="do not write OUT/preview/*.png")
    p.add_argument("--no-report", action="store_true", help="do not write OUT/report.html (the run's page: cloud in 3D, maps, summary)")
    p.add_argument("--provider", default="auto", choices=["auto", *PROVIDERS],
                   help="onnxruntime execution provider (auto: CUDA when onnxruntime has it, else CPU; tensorrt caches its engines, docs/gpu.md)")
    p.add_argument("--graph", default="auto", choices=GRAPH_CHOICES,
                   help="graph formulation (auto: the provider's, NAME.reference.onnx on GPUs when it lies beside the model)")
    add_option_flags(p, ReconstructOptions, ["threads"])
    p.add_argument("--no-fusion", action="store_true", help="write depth maps only, no point cloud")
    f = p.add_argument_group("fusion (OUT/fused.ply)")
    add_option_flags(f, ReconstructOptions, ["conf"])
    add_option_flags(f, FusionOptions, RUN_FUSION_FIELDS)
    add_option_flags(f, MMPOptions, RUN_MMP_FIELDS)
    add_option_flags(p, InferOptions, ["overwrite"])
    c = p.add_argument_group("Ray cluster (pip install 'pvamvsnet[cluster]')")
    c.add_argument(
        "--ray", nargs="?", const="", metavar="ADDRESS",
        help="spread the views over a Ray cluster: ADDRESS (host:port or ray://...), 'auto' (the running cluster), "
        "'local' (start one here); bare --ray: ray.init's default. SCENE may then be a folder of scene folders (OUT/<scene>/...)",
    )
    add_option_flags(c, ClusterOptions, ["workers", "cpus_per_worker"])
    add_debug_flag(p)
    return p


def options_of(args: argparse.Namespace) -> ReconstructOptions:
    """The library options the flags stand for (ValueError on a bad combination)."""
    return ReconstructOptions(
        infer=options_from_args(InferOptions, args, previews=not args.no_preview),
        fusion=options_from_args(FusionOptions, args, RUN_FUSION_FIELDS),
        mmp=options_from_args(MMPOptions, args, RUN_MMP_FIELDS),
        fuse=not args.no_fusion,
        report=not args.no_report,
        conf=args.conf,
        threads=args.threads,
    )


def run(args: argparse.Namespace) -> int:
    from pvamvs.core.progress import Progress
    from pvamvs.pipeline.reconstruction import reconstruct
    from pvamvs.runtime.bundled import bundled_model_path
    from pvamvs.runtime.onnx_model import DepthModel

    try:
        options = options_of(args)
    except ValueError as e:
        raise InputError(None, str(e)) from None
    if args.ray is not None:
        return run_cluster(args, options)
    scene = load_scene_from_args(args)
    model = DepthModel(args.onnx or bundled_model_path(), provider=args.provider, threads=args.threads, graph=args.graph)
    say(f"model {model.describe()}")
    say(f"scene {args.scene}: {scene.format}, {len(scene.views)} views; " + "; ".join(scene.notes))
    out = args.output or os.path.basename(os.path.normpath(args.scene)) + "-pva"
    rec = reconstruct(model, scene, out, options, Progress(len(scene.reference_ids())))
    result, fused = rec.result, rec.fused
    for w in result.warnings:
        say(f"warning: {w}")
    secs = [v.seconds for v in result.views]
    per = sum(secs) / len(secs) if secs else 0.0
    say(
        f"{len(result.views)} views in {rec.seconds:.1f} s ({per:.2f} s/view), "
        f"{len(result.resumed)} resumed from an earlier run, {len(result.skipped)} skipped; "
        f"wrote {out}/depth_est, confidence, cams, preview, summary.json"
    )
    turned = sum(1 for v in result.views if v.turns)
    if turned:
        say(f"{turned} of {len(result.views)} views turned upright for the network (--orient none: as they are); maps in their own orientation")
    if fused is not None:
        mmp = f", MMP replaced {fused.mmp_replaced} pixels" if fused.mmp_replaced is not None else ""
        dropped = f", dropped {fused.nonfinite_dropped} non-finite depths" if fused.nonfinite_dropped else ""
        say(f"fused {fused.points} points into {fused.path} (confidence > {rec.fusion_options.conf:g}){mmp}{dropped}")
    if rec.report is not None:
        r = rec.report
        say(f"report {r.path} ({r.bytes / 1e6:.1f} MB, {r.seconds:.1f} s): open it in a browser")
    noted = [v for v in result.views if v.note]
    for v in noted[:NOTES_SHOWN]:
        say(f"view {v.ref}: {v.note}")
    if len(noted) > NOTES_SHOWN:
        say(f"{len(noted) - NOTES_SHOWN} more views with a note (summary.json: views[].note)")
    for ref, why in result.skipped.items():
        say(f"view {ref} skipped: {why}")
    return 0


def scene_folders(root: str) -> list[str]:
    """``[root]`` when it is a scene, else its sub-folders that are scenes (sorted)."""
    from pvamvs.runtime.scene_loader import detect_format

    try:
        detect_format(root)
        return [root]
    except InputError as first:
        subs = sorted(os.path.join(root, d) for d in os.listdir(root) if os.path.isdir(os.path.join(root, d))) if os.path.isdir(root) else []
        found = []
        for d in subs:
            try:
                detect_format(d)
                found.append(d)
            except InputError:
                pass
        if not found:
            raise first from None
        return found


def run_cluster(args: argparse.Namespace, options: ReconstructOptions) -> int:
    """``--ray``: one scene, or every scene folder under SCENE, over Ray."""
    from pvamvs.core.progress import Progress
    from pvamvs.pipeline.cluster import reconstruct_on_ray
    from pvamvs.runtime.bundled import bundled_model_path

    try:
        cluster = ClusterOptions(address=args.ray or None, workers=args.workers, cpus_per_worker=args.cpus_per_worker)
    except ValueError as e:
        raise InputError(None, str(e)) from None
    folders = scene_folders(args.scene)
    single = folders == [args.scene]
    out = args.output or os.path.basename(os.path.normpath(args.scene)) + "-pva"
    jobs = []
    for folder in folders:
        scene = load_scene_from_args(argparse.Namespace(**{**vars(args), "scene": folder}))
        name = os.path.basename(os.path.normpath(folder))
        jobs.append((name, scene, out if single else os.path.join(out, name)))
        say(f"scene {folder}: {scene.format}, {len(scene.views)} views; " + "; ".join(scene.notes))
    total = sum(len(s.reference_ids()) for _, s, _ in jobs)
    run_ = reconstruct_on_ray(args.onnx or bundled_model_path(), jobs, options, cluster, args.provider, Progress(total), say)
    views = 0
    for name, _, out_dir in jobs:
        rec = run_.scenes[name]
        result, fused = rec.result, rec.fused
        views += len(result.views)
        for w in result.warnings:
            say(f"{name}: warning: {w}")
        cloud = f", fused {fused.points} points into {fused.path}" if fused is not None else ""
        say(f"{name}: {len(result.views)} views, {len(result.resumed)} resumed from an earlier run, {len(result.skipped)} skipped{cloud}; wrote {out_dir}")
    say(f"{len(jobs)} scene(s), {views} views in {run_.seconds:.1f} s ({run_.startup_seconds:.1f} s until the workers held the model) on a cluster with {run_.resources}")
    shares = ", ".join(
        f"worker {w.index} ({w.node}, pid {'/'.join(map(str, w.pids))}, model loaded in {w.load_seconds:.1f} s, graph: {w.graph}) "
        f"{w.views} views ({100 * w.views / max(views, 1):.0f}%), {w.fusions} fusions"
        for w in run_.workers
    )
    say(f"{len(run_.workers)} workers ran: {shares}")
    return 0


def say(text: str) -> None:
    print(f"pva-infer: {text}", file=sys.stderr)


def main(argv=None) -> int:
    return run_cli("pva-infer", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
