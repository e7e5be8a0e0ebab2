"""Peak memory of one reference view: the runtime's estimate (runtime.memory) against
the measured peak RSS, per model and size.

    python bench/bench_memory.py                                  # bundled model (N=5, D=192), 3 sizes
    python bench/bench_memory.py --va7                            # + VA-MVSNet exported with N=7, D=192 (torch)
    python bench/bench_memory.py --sizes 320x256,640x480 --onnx M.onnx

Each measurement is its own process (``--worker``): it loads the model (the
optimised graph from the user cache, as a second run does), notes its RSS
(what ``pva-infer``'s check starts from), runs ``DepthModel.infer`` once on N
random images at the size with D hypotheses, and reports its peak RSS
(``ru_maxrss``). The estimate is that RSS plus ``runtime.memory.run_bytes`` for
a one-view run; the table gives both and the error. 1600x1184 takes several
minutes per view on a 2-core CPU (run it with ``nice`` in the background).
``--va7`` exports ``../shared``'s released VA-MVSNet with N=7, D=192 first
(bench/common.py export_model; needs torch) into ``--work``.

    python bench/bench_memory.py --scene SCENE [-- PVA-INFER FLAGS]

checks a whole run instead: ``pva-infer SCENE`` in a fresh process, its peak RSS
against the estimate its summary records (``memory_estimate``: RSS at the check
plus ``run_bytes`` for the scene's views, levels and feature cache).
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import CHECKPOINTS, export_model, fmt_table, random_views, rss_mib, run_worker  # noqa: E402


def worker(args) -> None:
    from pvamvs.runtime.memory import RunShape, run_bytes
    from pvamvs.runtime.onnx_model import DepthModel

    w, h = (int(v) for v in args.worker.split("x"))
    model = DepthModel(args.onnx[0], threads=args.threads)
    loaded = rss_mib()
    n, d = model.views, model.info.depth_at(0)
    shape = RunShape(w, h, n, d, levels=1, scene_views=n, source_pixels=w * h, base_pixels=w * h, format=model.info.format,
                     feature_cache=model.feature_cache_size if model.caches_features else 0, arch=model.info.arch)
    estimate = loaded + run_bytes(shape) / 2**20
    images, cams, depths = random_views(0, n, w, h, d, 3.0)
    t0 = time.perf_counter()
    model.infer(images, cams, depths)
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"size": args.worker, "views": n, "depth": d, "graph": model.graph_source, "loaded_mib": loaded,
                      "estimate_mib": estimate, "peak_mib": peak, "seconds": seconds}))


def scene_worker(args, extra: list[str]) -> None:
    """pva-infer on a scene as this process's only child: its peak RSS and its estimate."""
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        proc = subprocess.run(["pva-infer", args.scene, "-o", out, *extra], capture_output=True, text=True)
        seconds = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(proc.stderr[-2000:])
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
        with open(os.path.join(out, "summary.json")) as f:
            summary = json.load(f)
    est = summary["memory_estimate"]
    print(json.dumps({"scene": args.scene, "flags": " ".join(extra), "views": len(summary["views"]),
                      "rss_before_mib": est["rss_before_bytes"] / 2**20, "estimate_mib": est["estimated_peak_bytes"] / 2**20,
                      "peak_mib": peak, "seconds": seconds}))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--onnx", action="append", help="model(s) to measure (default: the bundled model)")
    p.add_argument("--va7", action="store_true", help="also VA-MVSNet exported with N=7, D=192 (torch, ../shared)")
    p.add_argument("--sizes", default="320x256,640x480,1600x1184")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--work", default=os.path.join(os.path.expanduser("~"), ".cache", "pvamvsnet", "bench"))
    p.add_argument("--json", help="append each measurement to this file (JSON lines)")
    p.add_argument("--scene", help="measure a whole pva-infer run on this scene instead (flags after --)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--scene-worker", action="store_true", help=argparse.SUPPRESS)
    argv = sys.argv[1:]
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    args = p.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    if args.worker:
        return worker(args)
    if args.scene_worker:
        return scene_worker(args, extra)
    if args.scene:
        r = run_worker(__file__, ["--scene-worker", "--scene", args.scene, "--", *extra])
        if "error" in r:
            raise SystemExit(r["error"])
        err = (r["estimate_mib"] - r["peak_mib"]) / r["peak_mib"]
        print(fmt_table(["scene", "flags", "views", "RSS at check MiB", "estimate MiB", "peak RSS MiB", "error", "s"],
                        [[os.path.basename(os.path.normpath(args.scene)), r["flags"], r["views"], f"{r['rss_before_mib']:.0f}",
                          f"{r['estimate_mib']:.0f}", f"{r['peak_mib']:.0f}", f"{100 * err:+.1f}%", f"{r['seconds']:.0f}"]]))
        return None
    from pvamvs.runtime.bundled import bundled_model_path

    models = args.onnx or [bundled_model_path()]
    if args.va7:
        os.makedirs(args.work, exist_ok=True)
        va7 = os.path.join(args.work, "vamvsnet_n7_d192.onnx")
        if not os.path.isfile(va7):
            export_model(CHECKPOINTS["vamvsnet"], 7, 192, va7, "planes")
        models.append(va7)
    rows = []
    for model in models:
        run_worker(__file__, ["--worker", "64x64", "--onnx", model, "--threads", str(args.threads)])  # the graph into the cache
        for size in args.sizes.split(","):
            r = run_worker(__file__, ["--worker", size, "--onnx", model, "--threads", str(args.threads)])
            if "error" in r:
                rows.append([os.path.basename(model), size, "-", "-", "-", "-", r["error"][:60]])
                continue
            if args.json:
                with open(args.json, "a") as f:
                    f.write(json.dumps({"model": os.path.basename(model), **r}) + "\n")
            err = (r["estimate_mib"] - r["peak_mib"]) / r["peak_mib"]
            rows.append([os.path.basename(model), size, f"N={r['views']}, D={r['depth']}", f"{r['estimate_mib']:.0f}",
                         f"{r['peak_mib']:.0f}", f"{100 * err:+.1f}%", f"{r['seconds']:.1f}"])
            print(fmt_table(["model", "size", "N, D", "estimate MiB", "peak RSS MiB", "error", "s/view"], rows[-1:]), flush=True)
    print()
    print(fmt_table(["model", "size", "N, D", "estimate MiB", "peak RSS MiB", "error", "s/view"], rows))


if __name__ == "__main__":
    main()
