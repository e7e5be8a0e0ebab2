"""``pva-eval``: point-cloud (generic, DTU, Tanks and Temples) and depth-map evaluation.

    pva-eval PRED.ply --gt GT.ply [--tau T] [--max-dist M] [--json]
    pva-eval PRED.ply --gt stl001_total.ply --dtu-obsmask ObsMask1_10.mat --dtu-plane Plane1.mat
    pva-eval PRED.ply --gt Barn.ply --tt-crop Barn.json --tt-align Barn_trans.txt
    pva-eval --depths OUT/depth_est --gt-depths GT/depths [--tau T] [--json]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import Callable, Sequence

from pvamvs.core.cli_support import add_debug_flag, positive, run_cli
from pvamvs.core.errors import InputError
from pvamvs.evaluation.io import DEFAULT_MESH_SAMPLES
from pvamvs.evaluation.pointcloud import METRIC_KEYS, EmptyCloudError
from pvamvs.evaluation.progress import terminal_progress

PROG = "pva-eval"
DEFAULT_TAU = 1.0
DEFAULT_MAX_DIST = 20.0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Evaluate a point cloud against ground truth (accuracy, completeness, precision, "
        "recall, F-score; generic, DTU or Tanks-and-Temples rules) or depth maps against ground-truth maps.",
    )
    p.add_argument("pred", nargs="?", metavar="PRED", help="predicted point cloud or mesh (PLY/OBJ/STL/OFF/GLB or [N,3] .npy)")
    p.add_argument("--gt", metavar="GT", help="ground-truth point cloud or mesh (a mesh is sampled uniformly)")
    p.add_argument("--tau", type=positive(float), metavar="T",
                   help=f"distance threshold for precision/recall/F and depth 'within tau' "
                   f"(default {DEFAULT_TAU:g}; Tanks and Temples: the scene's tau)")
    p.add_argument("--max-dist", type=positive(float), default=DEFAULT_MAX_DIST, metavar="M",
                   help=f"cap on distances in accuracy/completeness (default {DEFAULT_MAX_DIST:g}; "
                   "DTU mode discards distances >= M instead, as the official script does)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--mesh-samples", type=positive(int), default=DEFAULT_MESH_SAMPLES, metavar="N",
                   help=f"points sampled from a mesh input (default {DEFAULT_MESH_SAMPLES})")
    p.add_argument("--seed", type=int, default=0, help="seed for mesh sampling and DTU thinning (default 0)")
    p.add_argument("--workers", type=int, default=-1,
                   help="threads for KD-tree queries (default -1: all cores); results do not depend on it")
    dtu = p.add_argument_group("DTU mode (GT = stl{scan}_total.ply)")
    dtu.add_argument("--dtu-obsmask", metavar="MAT", help="ObsMask{scan}_10.mat (ObsMask, BB, Res)")
    dtu.add_argument("--dtu-plane", metavar="MAT", help="Plane{scan}.mat (P)")
    tt = p.add_argument_group("Tanks and Temples mode")
    tt.add_argument("--tt-crop", metavar="JSON", help="crop volume (SelectionPolygonVolume JSON, e.g. Barn.json)")
    tt.add_argument("--tt-align", metavar="TXT", help="4x4 alignment applied to the prediction (e.g. Barn_trans.txt)")
    tt.add_argument("--tt-scene", metavar="NAME",
                    help="training scene whose tau to use (default: from the crop file's name)")
    dm = p.add_argument_group("depth-map mode")
    dm.add_argument("--depths", metavar="DIR", help="predicted depth maps (.pfm/.npy)")
    dm.add_argument("--gt-depths", metavar="DIR", help="ground-truth depth maps with the same names (0 = no depth)")
    add_debug_flag(p)
    return p


def _json_value(value):
    """NaN (a mean over nothing) becomes null: strict JSON has no NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_value(v) for k, v in value.items()}
    return value


def _cloud_text(metrics: dict, tau: float, header: str) -> str:
    pts = metrics["points"]
    lines = [header, f"points        pred {pts['pred']}  gt {pts['gt']}"]
    for key in ("accuracy", "completeness", "overall"):
        lines.append(f"{key:<13} {metrics[key]:.6g}")
    for key in ("precision", "recall", "fscore"):
        lines.append(f"{key:<13} {metrics[key]:.4f}  (tau {tau:g})")
    return "\n".join(lines)


def _depth_text(per_view: dict, overall: dict, tau: float) -> str:
    head = f"{'view':<24} {'pixels':>9} {'missing':>8} {'mae':>10} {'rel':>9} {'<1%':>7} {'<2%':>7} {'<tau':>7}"
    rows = [f"depth maps, tau {tau:g}", head]
    for name, r in [*per_view.items(), ("overall", overall)]:
        rows.append(
            f"{name:<24} {r['pixels']:>9d} {r['missing']:>8d} {r['mae']:>10.4g} {r['rel']:>9.4g} "
            f"{r['within_1pct']:>7.4f} {r['within_2pct']:>7.4f} {r['within_tau']:>7.4f}"
        )
    return "\n".join(rows)


def _check_mode(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    dtu = args.dtu_obsmask is not None or args.dtu_plane is not None
    tt = args.tt_crop is not None or args.tt_align is not None or args.tt_scene is not None
    depths = args.depths is not None or args.gt_depths is not None
    if depths:
        if args.depths is None or args.gt_depths is None:
            parser.error("depth-map mode needs both --depths and --gt-depths")
        if args.pred is not None or args.gt is not None or dtu or tt:
            parser.error("--depths/--gt-depths evaluate depth maps; give no point cloud or DTU/T&T options with them")
        return "depths"
    if args.pred is None or args.gt is None:
        parser.error("give PRED and --gt GT (or --depths DIR --gt-depths DIR)")
    if dtu and tt:
        parser.error("choose DTU (--dtu-*) or Tanks and Temples (--tt-*) options, not both")
    if dtu:
        if args.dtu_obsmask is None or args.dtu_plane is None:
            parser.error("DTU mode needs both --dtu-obsmask and --dtu-plane")
        return "dtu"
    return "tanks" if tt else "generic"


def _tanks_tau(args: argparse.Namespace) -> float:
    from pvamvs.evaluation.tanks import TANKS_TAU, scene_tau

    if args.tau is not None:
        return args.tau
    if args.tt_scene is not None:
        tau = scene_tau(args.tt_scene)
        if tau is None:
            raise InputError(None, f"unknown Tanks and Temples scene {args.tt_scene!r} "
                             f"(known: {', '.join(TANKS_TAU)}); pass --tau")
        return tau
    if args.tt_crop is not None:
        tau = scene_tau(os.path.splitext(os.path.basename(args.tt_crop))[0])
        if tau is not None:
            return tau
        raise InputError(args.tt_crop, "cannot tell the scene from this file name; pass --tt-scene or --tau")
    raise InputError(None, "Tanks and Temples mode needs --tau, --tt-scene or a crop file named after the scene")


def _run_clouds(args: argparse.Namespace, mode: str, curve: bool = False) -> tuple[dict, float, str]:
    from pvamvs.evaluation.io import load_points
    from pvamvs.evaluation.pointcloud import curve_thresholds

    progress = terminal_progress(sys.stderr)
    tau = _tanks_tau(args) if mode == "tanks" else (args.tau if args.tau is not None else DEFAULT_TAU)
    thresholds = curve_thresholds(tau) if curve else None
    # Options files are read before the (possibly large) clouds so a typo fails fast.
    if mode == "dtu":
        from pvamvs.evaluation.dtu import load_obs_mask, load_plane

        obs = load_obs_mask(args.dtu_obsmask)
        plane = load_plane(args.dtu_plane)
    elif mode == "tanks":
        from pvamvs.evaluation.tanks import load_alignment, load_crop

        crop = load_crop(args.tt_crop) if args.tt_crop is not None else None
        align = load_alignment(args.tt_align) if args.tt_align is not None else None
    pred = load_points(args.pred, mesh_samples=args.mesh_samples, seed=args.seed)
    gt = load_points(args.gt, mesh_samples=args.mesh_samples, seed=args.seed)
    try:
        if mode == "dtu":
            from pvamvs.evaluation.dtu import dtu_metrics

            metrics = dtu_metrics(pred, gt, obs, plane, tau=tau, max_dist=args.max_dist, seed=args.seed,
                                  workers=args.workers, progress=progress, thresholds=thresholds)
            header = f"DTU: prediction thinned to 0.2 mm, masked; distances >= {args.max_dist:g} dropped"
        elif mode == "tanks":
            from pvamvs.evaluation.tanks import tanks_metrics

            try:
                metrics = tanks_metrics(pred, gt, tau, crop=crop, transform=align, max_dist=args.max_dist,
                                        workers=args.workers, progress=progress, thresholds=thresholds)
            except EmptyCloudError:
                raise
            except ValueError as e:  # the alignment sends points to infinity
                raise InputError(args.tt_align, str(e)) from None
            header = f"Tanks and Temples: cropped, voxel {tau / 2:g}; distances capped at {args.max_dist:g}"
        else:
            from pvamvs.evaluation.pointcloud import cloud_metrics

            metrics = cloud_metrics(pred, gt, tau, args.max_dist, workers=args.workers, progress=progress,
                                    thresholds=thresholds)
            header = f"point clouds: distances capped at {args.max_dist:g}"
    except EmptyCloudError as e:
        raise InputError(args.pred if e.which == "pred" else args.gt, str(e)) from None
    return metrics, tau, header


def run(
    args: argparse.Namespace,
    parser: argparse.ArgumentParser,
    after: Callable[[dict, float, str], None] | None = None,
) -> int:
    """Evaluate and print; ``after(metrics, tau, header)`` then gets a point-cloud result
    with its ``"curve"`` (see :func:`pvamvs.evaluation.pointcloud.threshold_curve`)."""
    mode = _check_mode(parser, args)
    if after is not None and mode == "depths":
        parser.error("--report needs a point cloud (PRED --gt GT), not --depths")
    if mode == "depths":
        from pvamvs.evaluation.depthmaps import depth_folder_errors

        tau = args.tau if args.tau is not None else DEFAULT_TAU
        per_view, overall, unmatched = depth_folder_errors(args.depths, args.gt_depths, tau)
        if unmatched:
            print(f"{PROG}: warning: {len(unmatched)} depth maps in {args.depths} have no ground truth "
                  f"(e.g. {unmatched[0]}); skipped", file=sys.stderr)
        if args.json:
            out = {"tau": tau, "views": per_view, "overall": overall}
            print(json.dumps(_json_value(out)))
        else:
            print(_depth_text(per_view, overall, tau))
        return 0
    metrics, tau, header = _run_clouds(args, mode, curve=after is not None)
    if args.json:
        print(json.dumps(_json_value({k: metrics[k] for k in METRIC_KEYS})))
    else:
        print(_cloud_text(metrics, tau, header))
    if after is not None:
        after(metrics, tau, header)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    return run_cli(PROG, parser, lambda args: run(args, parser), argv)

