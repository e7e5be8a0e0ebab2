"""The OpenVINO execution provider against onnxruntime's CPU provider, side by side:
the same weights exported in both graph formulations, the same inputs, each run in
its own process; OpenVINO at fp32 and with the bf16 inference-precision hint (AMX),
its depth compared with the CPU provider's fp32 depth on the planes graph.

    python bench/bench_openvino.py --arch mvsnet --ov-python OV_VENV/bin/python
    python bench/bench_openvino.py --arch vamvsnet --ov-python OV_VENV/bin/python

``--ov-python``: the python of a separate venv with ``onnxruntime-openvino`` (it and
``onnxruntime`` install the same module, so they cannot share a venv) and this project
installed with ``--no-deps``. Inputs as ``bench_network.py`` (view 0 of ../shared's
temple at --size, no cached features, so every call computes all N views' features).
Nothing is asserted: this is a measurement, not a test.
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
    export_model,
    fmt_table,
    peak_rss_mib,
    run_worker,
    scene_inputs,
)

# impl -> (graph, provider, OpenVINO inference precision)
IMPLS = {
    "cpu-planes": ("planes", "cpu", None),
    "cpu-reference": ("reference", "cpu", None),
    "ov-planes": ("planes", "openvino", "f32"),
    "ov-reference": ("reference", "openvino", "f32"),
    "ov-reference-bf16": ("reference", "openvino", "bf16"),
}


def worker(args) -> None:
    import onnxruntime as ort

    feeds = dict(np.load(args.inputs))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = args.threads
    opts.enable_mem_pattern = False  # as the runtime's DepthModel
    opts.log_severity_level = 3
    _, provider, precision = IMPLS[args.worker]
    if provider == "cpu":
        providers = ["CPUExecutionProvider"]
    else:
        ov = {"device_type": "CPU", "num_of_threads": str(args.threads),
              "load_config": json.dumps({"CPU": {"INFERENCE_PRECISION_HINT": precision}})}
        providers = [("OpenVINOExecutionProvider", ov), "CPUExecutionProvider"]
    sess = ort.InferenceSession(args.onnx, opts, providers=providers)
    names = {i.name for i in sess.get_inputs()}
    fd = {k: feeds[k] for k in INPUTS if k in names}
    t0 = time.perf_counter()
    out = sess.run(["depth"], fd)
    warmup = time.perf_counter() - t0
    secs = []
    for _ in range(args.inner):
        t0 = time.perf_counter()
        out = sess.run(["depth"], fd)
        secs.append(time.perf_counter() - t0)
    np.save(args.out, out[0])
    print(json.dumps({"seconds": secs, "warmup": warmup, "peak_rss_mib": peak_rss_mib(), "provider": sess.get_providers()[0]}))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arch", choices=sorted(CHECKPOINTS), default="mvsnet")
    p.add_argument("--ckpt", help="checkpoint (default: the --arch one from ../shared)")
    p.add_argument("--size", default="640x480", help="WxH, multiples of 32")
    p.add_argument("--views", type=int, default=5)
    p.add_argument("--depths", type=int, default=192)
    p.add_argument("--impl", default="cpu-planes,ov-planes,ov-reference,ov-reference-bf16", help=f"comma list of {', '.join(IMPLS)}")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--inner", type=int, default=2, help="timed calls per process after the warm-up")
    p.add_argument("--ov-python", help="python of a venv with onnxruntime-openvino (for the ov-* rows)")
    p.add_argument("--timeout", type=float, default=1800)
    p.add_argument("--worker", choices=list(IMPLS), help=argparse.SUPPRESS)
    p.add_argument("--inputs", help=argparse.SUPPRESS)
    p.add_argument("--onnx", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args)
        return 0

    impls = [s.strip() for s in args.impl.split(",") if s.strip()]
    unknown = [i for i in impls if i not in IMPLS]
    if unknown:
        p.error(f"unknown --impl {', '.join(unknown)}")
    if any(IMPLS[i][1] == "openvino" for i in impls) and not args.ov_python:
        p.error("the ov-* rows need --ov-python (a venv with onnxruntime-openvino)")
    width, height = (int(v) for v in args.size.lower().split("x"))
    ckpt = args.ckpt or CHECKPOINTS[args.arch]
    tmp = tempfile.mkdtemp(prefix="pva-bench-ov-")
    inputs = os.path.join(tmp, "inputs.npz")
    np.savez(inputs, **scene_inputs(width, height, args.views, args.depths))
    models = {}
    for graph in sorted({IMPLS[i][0] for i in impls}):
        models[graph] = os.path.join(tmp, f"{graph}.onnx")
        t0 = time.perf_counter()
        export_model(ckpt, args.views, args.depths, models[graph], graph)
        print(f"exported the {graph} graph in {time.perf_counter() - t0:.0f} s", file=sys.stderr)

    results = {}
    for impl in impls:
        graph, provider, _ = IMPLS[impl]
        out = os.path.join(tmp, f"{impl}.npy")
        wargs = ["--worker", impl, "--inputs", inputs, "--onnx", models[graph], "--out", out,
                 "--threads", str(args.threads), "--inner", str(args.inner)]
        res = run_worker(os.path.abspath(__file__), wargs, python=args.ov_python if provider == "openvino" else None, timeout=args.timeout)
        res["out"] = out
        results[impl] = res
        msg = res.get("error") or f"{statistics.median(res['seconds']):.2f} s, peak {res['peak_rss_mib']:.0f} MiB on {res['provider']}"
        print(f"{impl}: {msg}", file=sys.stderr)

    ok = {k: v for k, v in results.items() if "error" not in v}
    base_name = next(iter(ok), None)
    base = np.load(ok[base_name]["out"]).astype(np.float64) if base_name else None
    rows = []
    for impl in impls:
        r = results[impl]
        if "error" in r:
            rows.append([impl, *IMPLS[impl][:2], "failed", "", "", "", ""])
            continue
        secs = statistics.median(r["seconds"])
        depth = np.load(r["out"]).astype(np.float64)
        rel = np.abs(depth - base) / np.abs(base)
        rows.append([
            impl, IMPLS[impl][0], r["provider"].replace("ExecutionProvider", ""), f"{secs:.2f}",
            f"{r['warmup']:.1f}", f"{r['peak_rss_mib']:.0f}",
            f"{statistics.median(ok[base_name]['seconds']) / secs:.2f}x",
            f"{np.median(rel):.1e} / {np.percentile(rel, 90):.1e} / {rel.max():.1e}",
        ])
    print(f"\n{args.arch} {width}x{height}, N={args.views}, D={args.depths}, {args.threads} threads, "
          f"median of {args.inner} calls after a warm-up, no cached features")
    print(fmt_table(
        ["impl", "graph", "provider", "s/call", "first call s", "peak RSS MiB", f"speed-up vs {base_name}",
         f"depth rel. diff vs {base_name}: median / p90 / max"],
        rows,
    ))
    return 0


if __name__ == "__main__":
    sys.exit(main())
