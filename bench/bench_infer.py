"""A whole ``pva-infer`` run, side by side: the runtime (exported ONNX model)
against the same command with torch eager (the project's models/, training
formulation under ``torch.no_grad``: in-place aggregation, native GroupNorm) as its network, on the same scene.

    python bench/bench_infer.py                         # temple, 16 views, 640x480, N=5, D=192, MVSNet weights
    python bench/bench_infer.py --arch vamvsnet         # the released VA-MVSNet configuration
    python bench/bench_infer.py --levels 3              # the default pyramid + MMP + fusion

The torch run is ``pva-infer`` itself with ``DepthModel`` replaced by a torch
stand-in that computes the same inputs (``DepthModel.infer``'s preprocessing)
and calls the checkpoint's ``DepthNet`` per reference view, as the public code
does; everything else (reading, hypotheses, writing, MMP, fusion) is the same
code. Each run is its own process; the two alternate for --repeat rounds.
Reported: network seconds per view (the pipeline's per-view timer, median),
the network's scene total, the whole command's wall time, peak RSS, and how
far the runtime's depth maps are from torch's.

Measured 2026-12-12, machine loaded by other jobs (load average 3-4 on 2 cores;
one round, so noisy), ``--repeat 1 --no-fusion``: VA-MVSNet torch 20.78 s/view,
2654 MiB vs runtime 9.17 s/view, 922 MiB (0.44x time, 0.35x RSS); MVSNet torch
7.35 s/view, 2430 MiB vs runtime 8.02 s/view, 1046 MiB (1.09x, 0.43x). Current figures: docs/performance.md.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import statistics
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import CHECKPOINTS, TEMPLE, fmt_table, peak_rss_mib, run_worker  # noqa: E402


class TorchDepthModel:
    """What ``pva-infer`` needs of a DepthModel, computed by torch eager."""

    def __init__(self, ckpt: str, views: int, depths: tuple[int, ...], threads: int):
        import torch

        from pvamvs.core.digest import file_sha256
        from pvamvs.core.onnx_contract import ModelInfo
        from pvamvs.models.checkpoint import load_checkpoint

        if threads:
            torch.set_num_threads(threads)
        self.net, cfg, _ = load_checkpoint(ckpt)
        self.net.eval()
        self.info = ModelInfo(cfg.arch, views, tuple(depths), cfg.cost_sign, cfg.depth_sampling, 1, "")
        self.path = ckpt
        self.provider = "torch-eager"
        self.on_gpu = False
        self.io_binding = False
        self.caches_features = False
        self.sha256 = file_sha256(ckpt)

    def describe(self) -> str:
        return f"{self.path}: {self.info.arch} through torch eager"

    def graph_record(self) -> dict:
        return {"file": self.path, "formulation": "torch eager", "precision": "fp32", "why": "", "io_binding": False}

    @property
    def views(self) -> int:
        return self.info.views

    def run(self, images, src_rot, src_trans, depth_values):
        import torch

        with torch.no_grad():
            out = self.net(*(torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)) for a in (images, src_rot, src_trans, depth_values)))
        return out["depth"].numpy(), out["confidence"].numpy()

    def infer(self, images, cameras, depth_values):
        return _RUNTIME_INFER(self, images, cameras, depth_values)


_RUNTIME_INFER = None


def worker(args) -> None:
    global _RUNTIME_INFER
    from pvamvs.cli import infer as cli
    from pvamvs.runtime import onnx_model

    _RUNTIME_INFER = onnx_model.DepthModel.infer
    if args.worker == "torch":
        depths = tuple(int(d) for d in args.depths.split(","))
        onnx_model.DepthModel = lambda *a, **k: TorchDepthModel(args.ckpt, args.views, depths, args.threads)  # noqa: E731
    argv = [args.scene, "--onnx", args.onnx, "-o", args.out, "--levels", str(args.levels), "--threads", str(args.threads),
            "--depth-sampling", "linear", "--interval-scale", "1", "--overwrite", "--no-preview"]
    if args.provider:
        argv += ["--provider", args.provider]
    if args.no_fusion:
        argv.append("--no-fusion")
    t0 = time.perf_counter()
    rc = cli.main(argv)
    wall = time.perf_counter() - t0
    with open(os.path.join(args.out, "summary.json")) as f:
        summary = json.load(f)
    secs = [v["seconds"] for v in summary["views"]]
    print(json.dumps({
        "rc": rc, "wall": wall, "per_view": statistics.median(secs), "network_total": sum(secs),
        "fusion": summary.get("fusion", {}).get("seconds"), "points": summary.get("fusion", {}).get("points"),
        "peak_rss_mib": peak_rss_mib(),
    }))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arch", choices=sorted(CHECKPOINTS), default="mvsnet")
    p.add_argument("--ckpt")
    p.add_argument("--onnx", help="exported model (default: export the checkpoint with --views/--depths)")
    p.add_argument("--scene", default=TEMPLE)
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--depths", default="192")
    p.add_argument("--levels", type=int, default=1)
    p.add_argument("--no-fusion", action="store_true")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--impl", default="torch,ort", help="comma list of torch, ort, openvino")
    p.add_argument("--ov-python", help="python of a venv with onnxruntime-openvino (for --impl openvino)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    p.add_argument("--provider", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args)
        return 0
    ckpt = args.ckpt or CHECKPOINTS[args.arch]
    tmp = tempfile.mkdtemp(prefix="pva-bench-infer-")
    onnx_path = args.onnx
    if not onnx_path:
        from pvamvs.core.digest import file_sha256 as sha256_of
        from pvamvs.export.onnx_export import export_onnx
        from pvamvs.models.checkpoint import load_checkpoint

        onnx_path = os.path.join(tmp, "model.onnx")
        net, _, _ = load_checkpoint(ckpt)
        export_onnx(net, onnx_path, args.views, tuple(int(d) for d in args.depths.split(",")), source_sha256=sha256_of(ckpt))
    impls = [s.strip() for s in args.impl.split(",") if s.strip()]
    results = {i: [] for i in impls}
    script = os.path.abspath(__file__)
    for r in range(args.repeat):
        for impl in impls:
            out = os.path.join(tmp, impl)
            wargs = ["--worker", impl, "--scene", args.scene, "--onnx", onnx_path, "--ckpt", ckpt, "--out", out,
                     "--views", str(args.views), "--depths", args.depths, "--levels", str(args.levels),
                     "--threads", str(args.threads)]
            if impl != "torch":
                wargs += ["--provider", {"ort": "cpu", "openvino": "openvino"}[impl]]
            if args.no_fusion:
                wargs.append("--no-fusion")
            res = run_worker(script, wargs, python=args.ov_python if impl == "openvino" else None, timeout=7200)
            results[impl].append(res)
            msg = res.get("error") or f"{res['per_view']:.2f} s/view, wall {res['wall']:.1f} s, peak {res['peak_rss_mib']:.0f} MiB"
            print(f"round {r + 1}/{args.repeat} {impl}: {msg}", file=sys.stderr)

    def depth_maps(impl):
        return {os.path.basename(f): f for f in glob.glob(os.path.join(tmp, impl, "depth_est", "*.pfm"))}

    from pvamvs.core.pfm import read_pfm

    rows, base = [], None
    for impl in impls:
        ok = [x for x in results[impl] if "error" not in x]
        if not ok:
            rows.append([impl, "failed"] + [""] * 6)
            continue
        per = statistics.median(x["per_view"] for x in ok)
        tot = statistics.median(x["network_total"] for x in ok)
        wall = statistics.median(x["wall"] for x in ok)
        rss = statistics.median(x["peak_rss_mib"] for x in ok)
        if base is None:
            base = (per, rss)
        diff = ""
        if impl != "torch" and "torch" in impls:
            ref, got = depth_maps("torch"), depth_maps(impl)
            rels = []
            for name in sorted(set(ref) & set(got)):
                a, b = read_pfm(ref[name]).astype(np.float64), read_pfm(got[name]).astype(np.float64)
                rels.append(np.abs(b - a) / np.abs(a))
            if rels:
                allrel = np.concatenate([r.ravel() for r in rels])
                diff = f"{np.median(allrel):.1e} / {allrel.max():.1e}"
        rows.append([impl, f"{per:.2f}", f"{tot:.1f}", f"{wall:.1f}", f"{rss:.0f}", f"{base[0] / per:.2f}x / {rss / base[1]:.2f}x",
                     str(ok[-1].get("points", "")), diff])
    print(f"\npva-infer {args.scene}: {args.arch}, N={args.views}, D={args.depths}, levels {args.levels}, "
          f"{'no fusion' if args.no_fusion else 'fusion'}, {args.threads} threads, {args.repeat} rounds")
    print(fmt_table(["impl", "network s/view", "network s/scene", "command wall s", "peak RSS MiB",
                     f"speed-up / RSS vs {impls[0]}", "fused points", "depth rel. diff median / max"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
