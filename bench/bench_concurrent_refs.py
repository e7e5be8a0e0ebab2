"""Reference views one after another on two intra-op threads, or two at a time on one each.

    python bench/bench_concurrent_refs.py --onnx M.onnx               # the temple's 16 views
    python bench/bench_concurrent_refs.py --onnx M.onnx --refs 0,1,6  # the three-reference command's

onnxruntime's CPU kernels scale unevenly over two threads (GridSample's sampling plan
is built on one), so two network calls at once, one thread each, could use the cores
better than one call on two threads. Each way runs in its own process (its peak RSS is
its own), alternating ``--repeat`` times, on the same session options as ``pva-infer``
and the same feature cache; the depth maps must agree bit for bit. Prints the network
time of all the references, per reference, peak RSS and features computed.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import TEMPLE, fmt_table, peak_rss_mib, run_worker  # noqa: E402

WAYS = {"sequential, 2 threads": (1, 2), "2 at a time, 1 thread each": (2, 1)}


def worker(args) -> dict:
    from pvamvs.pipeline.infer import ImageCache, InferOptions, infer_view, plan_sources
    from pvamvs.runtime.onnx_model import DepthModel
    from pvamvs.runtime.scene_loader import load_scene

    at_once, threads = WAYS[args.worker]
    scene = load_scene(args.scene)
    refs = [int(r) for r in args.refs.split(",")] if args.refs else scene.reference_ids()
    model = DepthModel(args.onnx, threads=threads)
    cache = ImageCache(scene, None)
    defaults = InferOptions()  # pva-infer's depth sampling, interval and sources
    sampling = defaults.depth_sampling or model.info.depth_sampling

    def one(ref: int) -> bytes:
        sources = plan_sources(scene, ref, model.views - 1, defaults)[0]
        res, _ = infer_view(model, cache, [ref] + sources, 0, sampling, defaults.interval_scale)
        return res.depth.tobytes()

    t0 = time.perf_counter()
    with ThreadPoolExecutor(at_once) as pool:
        depths = list(pool.map(one, refs))
    seconds = time.perf_counter() - t0
    digest = hashlib.sha256(b"".join(depths)).hexdigest()[:16]
    return {"seconds": seconds, "refs": len(refs), "rss": peak_rss_mib(), "computed": model.feature_stats["computed"], "digest": digest}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--onnx", required=True, help="exported model")
    p.add_argument("--scene", default=TEMPLE)
    p.add_argument("--refs", help="comma list of reference views (default: every view)")
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--worker", choices=sorted(WAYS), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        print(json.dumps(worker(args)))
        return 0
    runs: dict[str, list[dict]] = {w: [] for w in WAYS}
    for _ in range(args.repeat):
        for way in WAYS:
            wargs = ["--worker", way, "--onnx", args.onnx, "--scene", args.scene] + (["--refs", args.refs] if args.refs else [])
            r = run_worker(os.path.abspath(__file__), wargs)
            if "error" in r:
                print(f"{way}: {r['error']}", file=sys.stderr)
                return 1
            runs[way].append(r)
    digests = {r["digest"] for rs in runs.values() for r in rs}
    base = statistics.median(r["seconds"] for r in runs[next(iter(WAYS))])
    rows = []
    for way, rs in runs.items():
        s = statistics.median(r["seconds"] for r in rs)
        rows.append([way, " / ".join(f"{r['seconds']:.2f}" for r in rs), f"{s / rs[0]['refs']:.2f}", f"{base / s:.2f}x",
                     f"{max(r['rss'] for r in rs):.0f}", str(rs[0]["computed"])])
    print(f"\n{args.scene}, {runs[next(iter(WAYS))][0]['refs']} references, {args.repeat} runs each, alternating")
    print(fmt_table(["way", "network s (each run)", "s/reference (median)", "speed-up", "peak RSS MiB", "features computed"], rows))
    print("depth maps identical in every run" if len(digests) == 1 else f"depth maps DIFFER between runs: {sorted(digests)}")
    return 0 if len(digests) == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
