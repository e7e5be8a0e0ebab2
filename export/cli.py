"""``pva-export CKPT [-o OUT.onnx] [--views N] [--depths D[,D1,...]] [--graph G] [--precision P]``.

``pva-export MODEL.onnx --precision fp16 [-o OUT.onnx]``: an fp16 copy of an
exported fp32 model (the bundled one, say), checked against it."""
from __future__ import annotations

import argparse
import os
import sys
import time

from pvamvs.core.cli_support import add_debug_flag, finite, run_cli
from pvamvs.core.errors import InputError
from pvamvs.core.hypotheses import SAMPLINGS
from pvamvs.core.onnx_contract import check_fusion_conf

# The released evaluation setting: N=5 views, D=192 planes at each of 3 levels.
DEFAULT_VIEWS = 5
DEFAULT_DEPTHS = (192, 192, 192)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pva-export", description="Export a (PVA-)MVSNet checkpoint to one verified ONNX file.")
    p.add_argument("checkpoint", help="PVA-MVSNet, MVSNet_pytorch or pvamvsnet checkpoint (.ckpt/.pth)")
    p.add_argument("-o", "--output", help="output .onnx (default: the checkpoint's name with .onnx)")
    p.add_argument("--views", type=int, help=f"N, views per reference including it (default: the checkpoint's, else {DEFAULT_VIEWS})")
    p.add_argument("--depths", help="D per pyramid level, level 0 first, e.g. 192 or 192,96,48 (default: the checkpoint's, else 192,192,192)")
    p.add_argument("--arch", choices=["vamvsnet", "vamvsnet-pixel", "vamvsnet-voxel", "mvsnet"], help="override the architecture detected from the keys")
    p.add_argument("--cost-sign", type=int, choices=[-1, 1], help="override the softmax sign (MVSNet_pytorch +1, PVA-MVSNet -1)")
    p.add_argument("--depth-sampling", choices=SAMPLINGS, help="default hypothesis sampling recorded for the runtime")
    p.add_argument("--fusion-conf", type=finite, help="record the photometric threshold calibrated for this model (pva.fusion_conf; fusion uses it when the user gives none)")
    p.add_argument("--graph", choices=["planes", "reference", "both"], default="planes",
                   help="formulation: planes (default; tuned for CPUs), reference (the 3D-volume graph, for GPUs), "
                   "or both: OUT.onnx and OUT.reference.onnx, the runtime loading the one that suits its provider")
    p.add_argument("--precision", choices=["fp32", "fp16"], default="fp32",
                   help="fp16: weights and activations in float16 (for GPUs; inputs and outputs stay float32), see docs/gpu.md")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    add_debug_flag(p)
    return p


def parse_depths(text: str) -> tuple[int, ...]:
    try:
        depths = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise InputError(None, f"--depths takes comma-separated integers, got {text!r}") from None
    bad = [d for d in depths if d <= 0 or d % 8]
    if bad:
        raise InputError(None, f"--depths values must be positive multiples of 8, got {bad[0]}")
    return depths


def run(args: argparse.Namespace) -> int:
    if args.checkpoint.endswith(".onnx"):
        return convert(args)
    from pvamvs.core.digest import file_sha256 as sha256_of
    from pvamvs.core.onnx_contract import companion_path
    from pvamvs.export.onnx_export import export_onnx
    from pvamvs.models.checkpoint import load_checkpoint

    out = args.output or default_output(args.checkpoint)
    graphs = ["planes", "reference"] if args.graph == "both" else [args.graph]
    outs = {g: (out if i == 0 else companion_path(out, g)) for i, g in enumerate(graphs)}
    for path in outs.values():
        if os.path.exists(path) and not args.overwrite:
            raise InputError(path, "output exists; pass --overwrite to replace it")
    out_dir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(out_dir) or not os.access(out_dir, os.W_OK):
        raise InputError(out_dir, "output folder does not exist or is not writable")
    overrides = {"depth_sampling": args.depth_sampling} if args.depth_sampling else {}
    t0 = time.perf_counter()
    net, config, ckpt = load_checkpoint(args.checkpoint, arch=args.arch, cost_sign=args.cost_sign, **overrides)
    recorded = isinstance(ckpt.get("config"), dict)
    views = args.views or (config.views if recorded else DEFAULT_VIEWS)
    depths = parse_depths(args.depths) if args.depths else (config.depths if recorded else DEFAULT_DEPTHS)
    if views < 2:
        raise InputError(None, f"--views must be at least 2, got {views}")
    if args.fusion_conf is not None:
        try:
            check_fusion_conf(args.fusion_conf, "--fusion-conf")
        except ValueError as e:
            raise InputError(None, str(e)) from None
    print(f"pva-export: {args.checkpoint}: arch {config.arch}, cost sign {config.cost_sign:+d}, N={views}, D={','.join(map(str, depths))}, "
          f"{args.precision}", file=sys.stderr)
    source = sha256_of(args.checkpoint)
    for graph, path in outs.items():
        try:
            info, checks = export_onnx(net, path, views, depths, source_sha256=source, fusion_conf=args.fusion_conf,
                                       formulation=graph, precision=args.precision)
        except RuntimeError as e:
            raise InputError(args.checkpoint, f"export failed verification: {e}") from None
        say_checks(f"{graph} graph, {args.precision}", checks)
        size_mb = os.path.getsize(path) / 2**20
        print(f"pva-export: wrote {path} ({size_mb:.1f} MiB, {graph} graph, format {info.format}) in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


def convert(args: argparse.Namespace) -> int:
    """``pva-export MODEL.onnx --precision fp16``: the fp16 copy of an fp32 file."""
    from pvamvs.core.onnx_file import inspect_onnx_file
    from pvamvs.export.onnx_export import convert_onnx_to_fp16

    src = args.checkpoint
    if not os.path.isfile(src):
        raise InputError(src, "no such model file")
    if args.precision != "fp16" or args.graph != "planes" or args.views or args.depths or args.arch or args.cost_sign or args.depth_sampling \
            or args.fusion_conf is not None:
        raise InputError(src, "an .onnx input takes only --precision fp16 (and -o, --overwrite): its graph and settings are the file's")
    meta = inspect_onnx_file(src).metadata
    if meta.get("pva.precision", "fp32") != "fp32":
        raise InputError(src, f"already {meta['pva.precision']}")
    stem = src[:-5]
    reference = stem.endswith(".reference")
    out = args.output or (stem[: -len(".reference")] + "-fp16.reference.onnx" if reference else stem + "-fp16.onnx")
    if os.path.exists(out) and not args.overwrite:
        raise InputError(out, "output exists; pass --overwrite to replace it")
    t0 = time.perf_counter()
    try:
        checks = convert_onnx_to_fp16(src, out)
    except (ValueError, RuntimeError) as e:
        raise InputError(src, str(e).splitlines()[0][:200]) from None
    say_checks("fp16 against the fp32 file", checks, "compared with the fp32 file")
    print(f"pva-export: wrote {out} ({os.path.getsize(out) / 2**20:.1f} MiB, fp16) in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


def say_checks(what: str, checks, against: str = "verified against torch") -> None:
    for c in checks:
        print(
            f"pva-export: {what}: {against} at {c.width}x{c.height}, D={c.depth}: depth median rel "
            f"{c.depth_median_rel:.1e}, max rel {c.depth_max_rel:.1e}; confidence max abs {c.confidence_max_abs:.1e}, "
            f">0.5 agreement {c.confidence_mask_agreement:.4f}",
            file=sys.stderr,
        )


def default_output(checkpoint: str) -> str:
    """Where pva-export writes without ``-o``: the checkpoint's name with .onnx."""
    return os.path.splitext(checkpoint)[0] + ".onnx"


def main(argv=None) -> int:
    return run_cli("pva-export", build_parser(), run, argv)


if __name__ == "__main__":
    sys.exit(main())
