"""Network speed and memory, side by side: torch eager (the project's models/,
training formulation, run under ``torch.no_grad`` so that the aggregation
updates its volumes in place as the public code does in eval) against the exported ONNX model run by the runtime
(``pvamvs.runtime.onnx_model.DepthModel``), same weights, same inputs.

    python bench/bench_network.py --arch mvsnet --size 640x480            # MVSNet DTU weights
    python bench/bench_network.py --arch vamvsnet --size 640x480          # released VA-MVSNet config
    python bench/bench_network.py --arch vamvsnet --size 1600x1184 --views 7 --impl ort
    python bench/bench_network.py --arch mvsnet --impl torch,ort,openvino --ov-python OV_VENV/bin/python

Inputs: view 0 of ../shared's temple scene and its first N-1 pair sources,
resized to --size, D linear hypotheses spanning the cam file's range (random
but valid inputs when ../shared is absent). Weights: ../shared's MVSNet DTU
checkpoint or the released VA-MVSNet configuration (--ckpt for another).

Each measurement is its own process (peak RSS = that process's ``ru_maxrss``,
torch import included for torch, none for the runtime); one warm-up call, then
--inner timed calls. The implementations alternate, --repeat rounds, so that
they share the machine's background load; the table gives medians. The
runtime's depth is compared with torch's (median / max relative difference).
Nothing is asserted: this is a measurement, not a test.

Measured 2026-12-12, machine loaded by other jobs (current figures: docs/performance.md): ``--arch mvsnet
--size 640x480 --repeat 3``: best of 3 torch 6.99 s (7.79 CPU-s), 1958 MiB vs
runtime 7.71 s (8.29 CPU-s), 1008 MiB; ``--arch vamvsnet --size 1600x1184
--views 7 --impl ort --repeat 1``: 266.7 s (103.5 CPU-s), peak 5711 MiB.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time

import numpy as np

from pvamvs.core.onnx_contract import INPUTS

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import (  # noqa: E402
    CHECKPOINTS,
    count_gflop,
    cpu_seconds,
    export_model,
    fmt_table,
    peak_rss_mib,
    run_worker,
    scene_inputs,
)


def worker(args) -> None:
    feeds = dict(np.load(args.inputs))
    if args.worker == "torch":
        import torch

        from pvamvs.models.checkpoint import load_checkpoint
        from pvamvs.models.layers import export_formulation

        torch.set_num_threads(args.threads)
        net, _, _ = load_checkpoint(args.ckpt)
        net.eval()
        tensors = [torch.from_numpy(feeds[k]) for k in INPUTS]

        def call():
            with torch.no_grad(), export_formulation(args.formulation):
                out = net(*tensors)
            return out["depth"].numpy(), out["confidence"].numpy()

    else:
        from pvamvs.runtime.onnx_model import DepthModel

        provider = {"ort": "cpu", "openvino": "openvino", "cuda": "cuda"}[args.worker]
        model = DepthModel(args.onnx, provider=provider, threads=args.threads)

        def call():
            return model.run(*(feeds[k] for k in INPUTS))

    rss_ready = peak_rss_mib()
    t0 = time.perf_counter()
    call()
    warmup = time.perf_counter() - t0
    secs, cpus = [], []
    for _ in range(args.inner):
        c0, t0 = cpu_seconds(), time.perf_counter()
        depth, conf = call()
        secs.append(time.perf_counter() - t0)
        cpus.append(cpu_seconds() - c0)
    np.savez(args.out, depth=depth, confidence=conf)
    print(json.dumps({"seconds": secs, "cpu_seconds": cpus, "warmup": warmup, "rss_ready_mib": rss_ready, "peak_rss_mib": peak_rss_mib()}))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arch", choices=sorted(CHECKPOINTS), default="mvsnet")
    p.add_argument("--ckpt", help="checkpoint (default: the --arch one from ../shared)")
    p.add_argument("--onnx", help="an exported model to run (default: export the checkpoint)")
    p.add_argument("--size", default="640x480", help="WxH, multiples of 32")
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--depths", type=int, default=192)
    p.add_argument("--impl", default="torch,ort", help="comma list of torch, ort, openvino, cuda")
    p.add_argument("--graph", default="planes", choices=["planes", "reference"], help="formulation of the exported graph")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeat", type=int, default=3, help="rounds of all implementations, alternating")
    p.add_argument("--inner", type=int, default=1, help="timed calls per process after the warm-up")
    p.add_argument("--ov-python", help="python of a separate venv with onnxruntime-openvino (for --impl openvino)")
    p.add_argument("--timeout", type=float, default=1800)
    p.add_argument("--json", help="also write the results here")
    # worker mode
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--inputs", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    p.add_argument("--formulation", default="reference", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args)
        return 0

    width, height = (int(v) for v in args.size.lower().split("x"))
    ckpt = args.ckpt or CHECKPOINTS[args.arch]
    impls = [s.strip() for s in args.impl.split(",") if s.strip()]
    tmp = tempfile.mkdtemp(prefix="pva-bench-")
    inputs = os.path.join(tmp, "inputs.npz")
    np.savez(inputs, **scene_inputs(width, height, args.views, args.depths))
    onnx_path = args.onnx
    if any(i != "torch" for i in impls) and not onnx_path:
        onnx_path = os.path.join(tmp, "model.onnx")
        t0 = time.perf_counter()
        export_model(ckpt, args.views, args.depths, onnx_path, args.graph)
        print(f"exported {onnx_path} ({args.graph}) in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    gflop = count_gflop(ckpt, width, height, args.views, args.depths)

    results = {i: [] for i in impls}
    script = os.path.abspath(__file__)
    for r in range(args.repeat):
        for impl in impls:
            out = os.path.join(tmp, f"{impl}.npz")
            wargs = ["--worker", impl, "--inputs", inputs, "--out", out, "--ckpt", ckpt, "--onnx", onnx_path or "",
                     "--threads", str(args.threads), "--inner", str(args.inner)]
            python = args.ov_python if impl == "openvino" and args.ov_python else None
            res = run_worker(script, wargs, python=python, timeout=args.timeout)
            res["out"] = out
            results[impl].append(res)
            msg = res.get("error") or f"{statistics.median(res['seconds']):.2f} s, peak {res['peak_rss_mib']:.0f} MiB"
            print(f"round {r + 1}/{args.repeat} {impl}: {msg}", file=sys.stderr)

    ref = None
    if "torch" in results and all("error" not in x for x in results["torch"]):
        ref = np.load(results["torch"][-1]["out"])
    rows, summary = [], {}
    base = None
    for impl in impls:
        ok = [x for x in results[impl] if "error" not in x]
        if not ok:
            rows.append([impl, "failed", "", "", "", "", "", ""])
            continue
        secs = statistics.median([s for x in ok for s in x["seconds"]])
        best = min(s for x in ok for s in x["seconds"])
        cpu = statistics.median([s for x in ok for s in x["cpu_seconds"]])
        rss = statistics.median([x["peak_rss_mib"] for x in ok])
        if base is None:
            base = (secs, rss)
        diff = ""
        if ref is not None and impl != "torch":
            got = np.load(ok[-1]["out"])
            rel = np.abs(got["depth"].astype(np.float64) - ref["depth"]) / np.abs(ref["depth"])
            diff = f"{np.median(rel):.1e} / {rel.max():.1e}"
        summary[impl] = {"s_per_view": secs, "best": best, "cpu_s": cpu, "peak_rss_mib": rss, "gflops": gflop["real"] / secs}
        rows.append([
            impl, f"{secs:.2f}", f"{best:.2f}", f"{cpu:.2f}", f"{rss:.0f}",
            f"{gflop['real'] / secs:.0f} ({gflop['dense'] / secs:.0f})",
            f"{base[0] / secs:.2f}x / {rss / base[1]:.2f}x", diff,
        ])
    print(f"\n{args.arch} {width}x{height}, N={args.views}, D={args.depths}, {args.threads} threads, "
          f"{args.repeat} rounds x {args.inner}; {gflop['real']:.0f} GFLOP real ({gflop['dense']:.0f} dense); graph {args.graph}")
    print(fmt_table(
        ["impl", "s/view (median)", "best", "CPU s", "peak RSS MiB", "GFLOP/s real (dense)", f"speed-up / RSS vs {impls[0]}", "depth rel. diff median / max"],
        rows,
    ))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "gflop": gflop, "results": summary}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
