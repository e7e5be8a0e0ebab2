"""The GPU production path, side by side: torch eager on CUDA against the runtime
(CUDA fp32, CUDA fp16, the CPU-tuned "planes" graph on CUDA, TensorRT when present).

    python bench/bench_gpu.py                       # on a GPU machine: 640x480 N=5 and 1600x1184 N=7, D=192
    python bench/bench_gpu.py --ort-path DIR        # onnxruntime-gpu from `pip install --no-deps --target DIR onnxruntime-gpu`
    python bench/bench_gpu.py --prepare DIR         # export the models here (needs onnx), for a GPU machine without it
    python bench/bench_gpu.py --models DIR          # ... and use them there
    python bench/bench_gpu.py --dry-run             # tiny, on the CPU provider (automatic without CUDA)

The model is the released VA-MVSNet configuration (``ModelConfig()``: UNetDS2GN,
RegNetUS0GN, gated aggregation) with random weights (``--seed``), or ``--ckpt``'s;
it is exported at N=7 and N=5, D=192, as the reference (3D-volume) graph, its
fp16 copy (``pva-export M.onnx --precision fp16``'s path) and the planes graph,
each when a row first needs it, inside the budget (the planes graph takes
minutes: with less than 300 s left its rows are skipped; ``--prepare`` on
another machine avoids that).

Each measurement is its own process, one after another (the GPU to itself). A
scene of ``--calls + N`` random images with cameras stepping sideways; view i
takes images i..i+N-1, so, as in ``pva-infer``, the runtime's feature cache and
device banks reuse the images it saw (``DepthModel.infer``, the production path,
I/O binding on); torch runs the training formulation under ``no_grad`` on every
view. One warm-up view, then ``--calls`` timed views; s/view is their median and
includes the images' upload and the maps' download for both.

Peak GPU memory: torch's ``torch.cuda.max_memory_allocated`` (its allocator, no
CUDA context); for every process also ``nvidia-smi``'s memory.used sampled every
0.1 s, peak minus the idle reading before the process started (CUDA context,
cuDNN workspaces and onnxruntime's arena included: the one figure comparable
across torch and onnxruntime). Depth against torch: median / 90th percentile /
max of |d - d_torch| / d_torch over every timed view's pixels.

``--budget`` seconds (450) bounds the whole run: measurements that would start
after it are skipped and listed. Without CUDA (no GPU, torch without CUDA, or an
onnxruntime without the CUDA provider) the script runs its dry run and says so:
96x64, N=3, D=16, torch and the runtime on the CPU (the runtime with I/O binding
on, standing in for CUDA), TensorRT skipped. Nothing is asserted: the targets
(1600x1184 N=7 D=192: <= 0.15 s/view fp32, >= 2x torch's speed, <= 0.5x its
memory) are printed with the measured ratio.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
FOLDERS = ("core", "runtime", "fusion", "evaluation", "synthetic", "pipeline", "cli", "models", "export")
TARGET_S, TARGET_SPEEDUP, TARGET_MEMORY = 0.15, 2.0, 0.5
PLANES_EXPORT_S = 300  # what exporting and verifying the planes graph at D=192 may take; not started with less left
# name -> (graph file kind, provider, what the row is)
IMPLS = {
    "torch": ("", "", "torch eager, training formulation, fp32"),
    "cuda": ("reference", "cuda", "runtime, reference graph, fp32"),
    "cuda-fp16": ("reference-fp16", "cuda", "runtime, reference graph, fp16"),
    "cuda-planes": ("planes", "cuda", "runtime, planes graph, fp32"),
    "tensorrt": ("reference", "tensorrt", "runtime, TensorRT, reference graph, fp32 (engine built)"),
    "tensorrt-2": ("reference", "tensorrt", "runtime, TensorRT, second run (engine from the cache)"),
}


def ensure_pvamvs(scratch: str) -> None:
    """Import ``pvamvs`` from this checkout when it is not installed (a GPU machine
    with a bare copy of the tree): a folder with ``pvamvs/`` linking to its sub-packages."""
    try:
        import pvamvs.core  # noqa: F401
        return
    except ImportError:
        pass
    pkg = os.path.join(scratch, "shim", "pvamvs")
    os.makedirs(pkg, exist_ok=True)
    open(os.path.join(pkg, "__init__.py"), "w").close()
    for name in FOLDERS:
        link = os.path.join(pkg, name)
        if not os.path.exists(link):
            os.symlink(os.path.join(REPO, name), link)
    sys.path.insert(0, os.path.dirname(pkg))
    os.environ["PYTHONPATH"] = os.path.dirname(pkg) + os.pathsep + os.environ.get("PYTHONPATH", "")


# ---------------------------------------------------------------- the model


def released_net(views: int, depth: int, seed: int, ckpt: str | None):
    import torch

    from pvamvs.models import ModelConfig, build_model

    if ckpt:
        from pvamvs.models.checkpoint import load_checkpoint

        net, _, _ = load_checkpoint(ckpt)
        return net.eval()
    torch.manual_seed(seed)
    net = build_model(ModelConfig(views=views, depths=(depth,)))
    # random BatchNorm statistics too, so the graph is not the identity there
    for m in net.modules():
        if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
            m.running_mean.uniform_(-0.1, 0.1)
            m.running_var.uniform_(0.5, 1.5)
    return net.eval()


def prepare(folder: str, views: int, depth: int, seed: int, ckpt: str | None, kind: str, say) -> None:
    """Export the graph ``kind`` at N=``views`` into ``folder`` unless it is there
    (weights as weights-N.pt, for the torch rows)."""
    import torch

    from pvamvs.export.onnx_export import convert_onnx_to_fp16, export_onnx

    os.makedirs(folder, exist_ok=True)
    weights = os.path.join(folder, f"weights-{views}.pt")
    path = model_file(folder, views, kind) if kind else weights
    if os.path.exists(path) and os.path.exists(weights):
        return
    if kind == "reference-fp16":
        prepare(folder, views, depth, seed, ckpt, "reference", say)
        t0 = time.perf_counter()
        convert_onnx_to_fp16(model_file(folder, views, "reference"), path, verify_size=(64, 96))
        say(f"converted {os.path.basename(path)} in {time.perf_counter() - t0:.0f} s")
        return
    net = released_net(views, depth, seed, ckpt)
    if not os.path.exists(weights):
        torch.save(net.state_dict(), weights)
    if kind and not os.path.exists(path):
        t0 = time.perf_counter()
        export_onnx(net, path, views, (depth,), formulation=kind, verify_size=(64, 96))
        say(f"exported {os.path.basename(path)} in {time.perf_counter() - t0:.0f} s")


def model_file(folder: str, views: int, kind: str) -> str:
    return os.path.join(folder, {"reference": f"m{views}.reference.onnx", "planes": f"m{views}.onnx",
                                 "reference-fp16": f"m{views}-fp16.reference.onnx"}[kind])


# ---------------------------------------------------------------- workers


def scene(w: int, h: int, n: int, d: int, calls: int, seed: int):
    sys.path.insert(0, HERE)
    from common import random_views

    images, cams, hyp = random_views(seed, calls + n, w, h, d, 3.0)
    return images, cams, hyp, [list(range(i, i + n)) for i in range(calls + 1)]


def torch_feeds(images, cams, hyp, ids, device):
    import torch

    from pvamvs.core.camera import relative_projection
    from pvamvs.core.onnx_contract import FEATURE_STRIDE

    feat = [cams[i].scaled(1.0 / FEATURE_STRIDE) for i in ids]
    rel = [relative_projection(feat[0], c) for c in feat[1:]]
    arrays = (
        np.stack([images[i].transpose(2, 0, 1) for i in ids])[None],
        np.stack([r for r, _ in rel])[None],
        np.stack([t for _, t in rel])[None],
        np.asarray(hyp)[None],
    )
    return [torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(device) for a in arrays]


def worker(args) -> None:
    w, h = (int(v) for v in args.size.split("x"))
    images, cams, hyp, views = scene(w, h, args.views, args.depth, args.calls, args.seed)
    depths, times, out = [], [], {}
    if args.worker == "torch":
        import torch

        from pvamvs.models import ModelConfig, build_model

        device = "cuda" if args.device == "cuda" else "cpu"
        net = build_model(ModelConfig(views=args.views, depths=(args.depth,)))
        net.load_state_dict(torch.load(os.path.join(args.models, f"weights-{args.views}.pt"), map_location="cpu"))
        net = net.eval().to(device)
        sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
        if device == "cuda":
            torch.cuda.reset_peak_memory_stats()
        t_load = 0.0
        with torch.no_grad():
            for k, ids in enumerate(views):
                sync()
                t0 = time.perf_counter()
                res = net(*torch_feeds(images, cams, hyp, ids, device))
                depth = res["depth"][0].cpu().numpy()
                sync()
                if k:
                    times.append(time.perf_counter() - t0)
                    depths.append(depth)
                else:
                    t_load = time.perf_counter() - t0
        out = {"load_s": t_load, "note": f"torch {torch.__version__}, warm-up view {t_load:.2f} s"}
        if device == "cuda":
            out["allocator_peak_mib"] = torch.cuda.max_memory_allocated() / 2**20
    else:
        import onnxruntime as ort

        from pvamvs.runtime.onnx_model import DepthModel

        kind, provider, _ = IMPLS[args.worker]
        if args.device == "cpu":
            provider = "cpu"
        graph = "planes" if kind == "planes" else "reference"
        if provider != "cpu" and hasattr(ort, "preload_dlls"):
            # CUDA and cuDNN from the nvidia-* wheels torch brought, when the system has none
            try:
                ort.preload_dlls()
            except Exception as e:  # the session below says whether CUDA loaded
                print(f"preload_dlls: {e}", file=sys.stderr)
        model = DepthModel(model_file(args.models, args.views, kind), provider=provider, graph=graph, io_binding=True,
                           cache_dir=args.cache)
        if provider != "cpu" and model.provider == "CPUExecutionProvider":
            # a CUDA provider that failed to load leaves onnxruntime on the CPU: minutes per view here
            raise SystemExit(f"{provider} did not load in onnxruntime {ort.__version__} (it fell back to the CPU): check its CUDA/cuDNN libraries")
        for k, ids in enumerate(views):
            t0 = time.perf_counter()
            res = model.infer([images[i] for i in ids], [cams[i] for i in ids], hyp)
            if k:
                times.append(time.perf_counter() - t0)
                depths.append(res.depth)
        out = {"load_s": model.load_seconds, "provider": model.provider,
               "note": f"onnxruntime {ort.__version__}, {model.provider}, {model.graph}/{model.precision}, load {model.load_seconds:.1f} s "
                       f"({model.graph_source}), features {model.feature_stats}"}
    np.save(os.path.join(args.out, f"{args.worker}.npy"), np.stack(depths))
    print(json.dumps({"s_per_view": float(np.median(times)), "times": times, **out}))


# ---------------------------------------------------------------- the parent


def gpu_memory_used() -> float | None:
    try:
        text = subprocess.run(["nvidia-smi", "--query-gpu=memory.used", "--format=csv,noheader,nounits", "-i", "0"],
                              capture_output=True, text=True, timeout=10).stdout
        return float(text.strip().splitlines()[0])
    except (OSError, ValueError, IndexError, subprocess.SubprocessError):
        return None


def run_measured(cmd: list[str], timeout: float) -> tuple[dict, float | None]:
    """Run one worker; its JSON line and nvidia-smi's peak memory.used above idle (MiB)."""
    idle = gpu_memory_used()
    peak = [idle]
    done = threading.Event()

    def sample():
        while not done.wait(0.1):
            used = gpu_memory_used()
            if used is not None and (peak[0] is None or used > peak[0]):
                peak[0] = used

    poller = threading.Thread(target=sample, daemon=True) if idle is not None else None
    if poller:
        poller.start()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}, None
    finally:
        done.set()
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()][-3:]
        return {"error": f"exit {proc.returncode}: " + " | ".join(tail)[-300:]}, None
    return json.loads(lines[-1]), (peak[0] - idle) if idle is not None and peak[0] is not None else None


def cuda_status(ort_path: str | None) -> tuple[bool, bool, str]:
    """(torch has CUDA, onnxruntime has the CUDA provider, what was found) in a fresh process."""
    code = ("import json, sys\nr = {}\ntry:\n import torch; r['torch'] = torch.cuda.is_available(); r['tv'] = torch.__version__\n"
            "except Exception as e: r['torch'] = False; r['tv'] = repr(e)\n"
            "try:\n import onnxruntime as o; r['ort'] = o.get_available_providers(); r['ov'] = o.__version__\n"
            "except Exception as e: r['ort'] = []; r['ov'] = repr(e)\nprint(json.dumps(r))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    try:
        r = json.loads(proc.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return False, False, proc.stderr.strip()[-200:]
    return bool(r["torch"]), "CUDAExecutionProvider" in r["ort"], \
        f"torch {r['tv']} (CUDA {'yes' if r['torch'] else 'no'}), onnxruntime {r['ov']} ({', '.join(r['ort'])})"


def rel_stats(depth: np.ndarray, ref: np.ndarray) -> tuple[float, float, float]:
    rel = np.abs(depth.astype(np.float64) - ref) / np.maximum(np.abs(ref), 1e-12)
    return float(np.median(rel)), float(np.percentile(rel, 90)), float(rel.max())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="1600x1184:7,640x480:5", help="WxH:N, comma-separated")
    p.add_argument("--depth", type=int, default=192)
    p.add_argument("--calls", type=int, default=4, help="timed views per measurement (after one warm-up)")
    p.add_argument("--impl", default="torch,cuda,cuda-fp16,cuda-planes,tensorrt,tensorrt-2", help=f"from {', '.join(IMPLS)}")
    p.add_argument("--ckpt", help="weights (default: random, --seed)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ort-path", help="folder holding onnxruntime-gpu (pip install --no-deps --target DIR), put first on the path")
    p.add_argument("--models", help="use the graphs --prepare wrote there")
    p.add_argument("--prepare", metavar="DIR", help="only export the graphs into DIR (then run with --models DIR on the GPU machine)")
    p.add_argument("--dry-run", action="store_true", help="tiny, on the CPU (automatic without CUDA)")
    p.add_argument("--budget", type=float, default=450.0, help="seconds; measurements after it are skipped")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--size", help=argparse.SUPPRESS)
    p.add_argument("--views", type=int, help=argparse.SUPPRESS)
    p.add_argument("--device", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    p.add_argument("--cache", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.ort_path:
        path = os.path.abspath(args.ort_path)
        sys.path.insert(0, path)
        os.environ["PYTHONPATH"] = path + os.pathsep + os.environ.get("PYTHONPATH", "")
    if args.worker:
        worker(args)
        return 0
    t_start = time.perf_counter()
    say = lambda msg: print(f"bench_gpu: {msg}", flush=True)  # noqa: E731
    scratch = tempfile.mkdtemp(prefix="pva-bench-gpu-")
    try:
        ensure_pvamvs(scratch)
        impls = [i.strip() for i in args.impl.split(",") if i.strip()]
        unknown = [i for i in impls if i not in IMPLS]
        if unknown:
            p.error(f"unknown --impl {unknown[0]} (choose from {', '.join(IMPLS)})")
        sizes = [(s.split(":")[0], int(s.split(":")[1])) for s in args.sizes.split(",")]
        if args.prepare:
            for n in sorted({n for _, n in sizes}):
                for kind in dict.fromkeys(IMPLS[i][0] for i in impls):
                    prepare(args.prepare, n, args.depth, args.seed, args.ckpt, kind, say)
            return 0
        torch_cuda, ort_cuda, found = cuda_status(args.ort_path)
        say(f"found {found}")
        skipped: list[str] = []
        dry = args.dry_run or not (torch_cuda and ort_cuda)
        device = "cpu" if dry else "cuda"
        if dry:
            why = "--dry-run given" if args.dry_run else ("torch has no CUDA" if not torch_cuda else "onnxruntime has no CUDAExecutionProvider (give --ort-path)")
            say(f"DRY RUN ({why}): 96x64, N=3, D=16, on the CPU; the runtime rows use the CPU provider with I/O binding on, "
                "standing in for CUDA; no GPU figures")
            sizes, args.depth = [("96x64", 3)], 16
            if args.models:
                say("dry run: --models left aside (its graphs are for the real sizes); exporting the tiny ones")
                args.models = None
            if "tensorrt" in impls or "tensorrt-2" in impls:
                skipped.append("tensorrt: no GPU in a dry run")
            impls = [i for i in impls if not i.startswith("tensorrt")]
        elif any(i.startswith("tensorrt") for i in impls):
            has_trt = subprocess.run([sys.executable, "-c", "import onnxruntime as o; print('TensorrtExecutionProvider' in o.get_available_providers())"],
                                     capture_output=True, text=True).stdout.strip() == "True"
            if not has_trt:
                skipped.append("tensorrt: this onnxruntime has no TensorrtExecutionProvider")
                impls = [i for i in impls if not i.startswith("tensorrt")]
        # exported when first needed, inside the budget: the planes graph at D=192 takes
        # minutes to export and verify, and its rows come after the ones the targets need
        models = args.models or os.path.join(scratch, "models")
        cache = os.path.join(scratch, "cache")  # PVA_CACHE_DIR of the runtime rows: TensorRT's second run reads the first's engine
        rows, results = [], {}
        # the rows the targets need first, for every size; then the planes graph, then TensorRT (its engine builds take longest)
        phases = [[i for i in impls if i in group] for group in (("torch", "cuda", "cuda-fp16"), ("cuda-planes",), ("tensorrt", "tensorrt-2"))]
        for size, n, impl in [(size, n, impl) for phase in phases for size, n in sizes for impl in phase]:
            label = f"{size} N={n} {impl}"
            left = args.budget - (time.perf_counter() - t_start)
            if left < 20:
                skipped.append(f"{label}: past the {args.budget:.0f} s budget")
                continue
            if not args.models:
                kind = IMPLS[impl][0]
                if kind == "planes" and not os.path.exists(model_file(models, n, kind)) and left < PLANES_EXPORT_S and not dry:
                    skipped.append(f"{label}: {left:.0f} s left, and exporting the planes graph takes minutes (prepare it: --prepare DIR, then --models DIR)")
                    continue
                prepare(models, n, args.depth, args.seed, args.ckpt, kind, say)
                left = args.budget - (time.perf_counter() - t_start)
                if left < 20:
                    skipped.append(f"{label}: past the {args.budget:.0f} s budget after exporting its graph")
                    continue
            cmd = [sys.executable, os.path.abspath(__file__), "--worker", impl, "--size", size, "--views", str(n),
                   "--depth", str(args.depth), "--calls", str(args.calls), "--seed", str(args.seed), "--models", models,
                   "--device", device, "--out", scratch, "--cache", cache]
            if args.ort_path:
                cmd += ["--ort-path", args.ort_path]
            t0 = time.perf_counter()
            res, smi = run_measured(cmd, timeout=left)
            say(f"{label}: {res.get('error') or res.get('note')} ({time.perf_counter() - t0:.0f} s)")
            if "error" in res:
                rows.append([size, str(n), impl, IMPLS[impl][2], "failed", "", "", "", res["error"][:80]])
                continue
            depth = np.load(os.path.join(scratch, f"{impl}.npy"))
            results[(size, impl)] = (res, smi, depth)
            if impl == "torch":
                diff = "(reference)"
            elif (size, "torch") in results:
                med, p90, mx = rel_stats(depth, results[(size, "torch")][2])
                diff = f"{med:.1e} / {p90:.1e} / {mx:.1e}"
            else:
                diff = "no torch row"
            note = ""
            if impl != "torch" and not dry and res.get("provider") not in ("CUDAExecutionProvider", "TensorrtExecutionProvider"):
                note = f"ran on {res.get('provider')}!"
            alloc = res.get("allocator_peak_mib")
            rows.append([size, str(n), impl, IMPLS[impl][2], f"{res['s_per_view']:.3f}", f"{res['load_s']:.1f}",
                         f"{alloc:.0f}" if alloc is not None else "", f"{smi:.0f}" if smi is not None else "n/a", diff, note])
        sys.path.insert(0, HERE)
        from common import fmt_table

        order = {(size, impl): k for k, (size, impl) in enumerate((size, impl) for size, _ in sizes for impl in IMPLS)}
        rows.sort(key=lambda r: order[(r[0], r[2])])
        print()
        print(fmt_table(["size", "N", "impl", "what", "s/view", "load s", "torch alloc peak MiB", "nvidia-smi peak MiB",
                         "depth vs torch: median / p90 / max rel", "note"], [r + [""] * (10 - len(r)) for r in rows]))
        for size, n in sizes:
            t, c = results.get((size, "torch")), results.get((size, "cuda"))
            if t and c and not dry:
                speed = t[0]["s_per_view"] / c[0]["s_per_view"]
                mem = (c[1] / t[1]) if c[1] and t[1] else None
                say(f"{size} N={n}: runtime CUDA fp32 {c[0]['s_per_view']:.3f} s/view (target <= {TARGET_S} at 1600x1184), "
                    f"{speed:.2f}x torch's speed (target >= {TARGET_SPEEDUP}), "
                    + (f"{mem:.2f}x its nvidia-smi peak (target <= {TARGET_MEMORY})" if mem else "memory ratio n/a"))
        for s in skipped:
            say(f"skipped {s}")
        say(f"done in {time.perf_counter() - t_start:.0f} s" + (" (dry run: the script works; no GPU figures)" if dry else ""))
        return 0
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
