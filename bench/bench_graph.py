"""The exported graph with its loops kept (ONNX Scan/Loop, the default) against the
same model unrolled (every depth chunk and view a copy), side by side.

    python bench/bench_graph.py                        # VA-MVSNet N=5 D=192, 640x480, 2 rounds
    python bench/bench_graph.py --arch mvsnet --size 320x256 --rounds 3

Exports the released configuration (random weights, seed 0) both ways (export time
and CPU time of each), then alternates one process per graph per round: session
creation, two calls on the same example input, peak RSS. Wall and CPU seconds are
both shown: on a loaded machine the CPU seconds (one intra-op thread by default)
are what to compare. Prints the depth difference between the two graphs.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import cpu_seconds, fmt_table, peak_rss_mib, run_worker  # noqa: E402


def count_nodes(graph) -> int:
    import onnx

    return sum(1 + sum(count_nodes(a.g) for a in n.attribute if a.type == onnx.AttributeProto.GRAPH) for n in graph.node)


def export(args) -> None:
    import onnx
    import torch

    from pvamvs.export.onnx_export import export_onnx
    from pvamvs.models import ModelConfig, build_model
    from pvamvs.models.config import DEFAULT_COST_SIGN

    torch.manual_seed(0)
    net = build_model(ModelConfig(arch=args.arch, views=args.views, depths=(args.depth,), cost_sign=DEFAULT_COST_SIGN[args.arch])).eval()
    t, c = time.perf_counter(), cpu_seconds()
    export_onnx(net, args.out, args.views, (args.depth,), loops=args.loops == "1")
    wall, cpu = time.perf_counter() - t, cpu_seconds() - c
    print(json.dumps({"export_s": wall, "export_cpu_s": cpu, "nodes": count_nodes(onnx.load(args.out).graph)}))


def run(args) -> None:
    import numpy as np
    import onnxruntime as ort

    from pvamvs.export.onnx_export import example_inputs

    w, h = map(int, args.size.split("x"))
    feeds = example_inputs(args.views, args.depth, h, w, seed=1)
    so = ort.SessionOptions()
    so.log_severity_level = 3
    so.intra_op_num_threads = args.threads
    so.enable_mem_pattern = False  # as the runtime runs it (runtime/onnx_model.py)
    t, c = time.perf_counter(), cpu_seconds()
    sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    out = {"session_s": time.perf_counter() - t, "session_cpu_s": cpu_seconds() - c, "calls": []}
    for _ in range(2):
        t, c = time.perf_counter(), cpu_seconds()
        depth = sess.run(["depth"], feeds)[0]
        out["calls"].append([time.perf_counter() - t, cpu_seconds() - c])
    np.save(args.model + ".depth.npy", depth)
    out["rss_mib"] = peak_rss_mib()
    print(json.dumps(out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", default="vamvsnet")
    ap.add_argument("--views", type=int, default=5)
    ap.add_argument("--depth", type=int, default=192)
    ap.add_argument("--size", default="640x480", help="WxH")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--work", default=None, help="folder for the two models (default: a temporary one)")
    ap.add_argument("--worker", choices=["export", "run"])
    ap.add_argument("--loops", default="1")
    ap.add_argument("--out")
    ap.add_argument("--model")
    args = ap.parse_args()
    if args.worker == "export":
        return export(args)
    if args.worker == "run":
        return run(args)

    import numpy as np

    work = args.work or tempfile.mkdtemp(prefix="bench_graph_")
    os.makedirs(work, exist_ok=True)
    me = os.path.abspath(__file__)
    common = ["--arch", args.arch, "--views", str(args.views), "--depth", str(args.depth)]
    graphs = {"loops": "1", "unrolled": "0"}
    exports, runs = {}, {g: [] for g in graphs}
    for name, flag in graphs.items():
        path = os.path.join(work, f"{name}.onnx")
        print(f"exporting {name} ...", file=sys.stderr, flush=True)
        exports[name] = run_worker(me, ["--worker", "export", "--loops", flag, "--out", path, *common])
        if "error" in exports[name]:
            raise SystemExit(f"export of {name} failed: {exports[name]['error']}")
    for r in range(args.rounds):
        for name in graphs:
            print(f"round {r + 1}: {name} ...", file=sys.stderr, flush=True)
            res = run_worker(me, ["--worker", "run", "--model", os.path.join(work, f"{name}.onnx"), "--size", args.size,
                                  "--threads", str(args.threads), *common])
            if "error" in res:
                raise SystemExit(f"{name} failed: {res['error']}")
            runs[name].append(res)
    rows = []
    for name in graphs:
        e, rs = exports[name], runs[name]
        calls = [c for r in rs for c in r["calls"]]
        rows.append([
            name, str(e["nodes"]), f"{e['export_s']:.1f} / {e['export_cpu_s']:.1f}",
            ", ".join(f"{r['session_s']:.2f} / {r['session_cpu_s']:.2f}" for r in rs),
            ", ".join(f"{w:.2f} / {c:.2f}" for w, c in calls),
            f"{max(r['rss_mib'] for r in rs):.0f}",
        ])
    print(f"{args.arch} N={args.views} D={args.depth} {args.size}, {args.threads} intra-op thread(s), "
          f"load average {os.getloadavg()[0]:.1f}; seconds as wall / CPU")
    print(fmt_table(["graph", "nodes", "export s", "session s (per round)", "call s (per call)", "peak RSS MiB"], rows))
    a, b = (np.load(os.path.join(work, f"{g}.onnx.depth.npy")).astype(np.float64) for g in graphs)
    rel = np.abs(a - b) / np.abs(b)
    print(f"depth, loops vs unrolled: median rel {np.median(rel):.1e}, max rel {rel.max():.1e}")


if __name__ == "__main__":
    main()
