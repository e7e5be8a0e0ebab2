"""Shared pieces of the side-by-side benchmarks: inputs, FLOP counts, workers.

Every measurement runs in its own subprocess (``python bench/X.py --worker ...``)
so that its peak RSS (``ru_maxrss``) is its own; the parent interleaves the
implementations (torch, ort, torch, ort, ...) so that they share the machine's
background load fairly, and reports medians.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.environ.get("PVA_SHARED", os.path.join(os.path.dirname(REPO), "shared"))
TEMPLE = os.path.join(SHARED, "data", "mvsnet_format", "temple")
CHECKPOINTS = {
    "mvsnet": os.path.join(SHARED, "weights", "mvsnet_dtu_model_000014.ckpt"),
    "vamvsnet": os.path.join(SHARED, "golden", "vamvsnet_official", "model_000000.ckpt"),
}


def kill_until_gone(find_pids, tries: int) -> None:
    """SIGKILL every process ``find_pids()`` lists, again until it lists none (a
    cluster's processes may start others while they die), at most ``tries`` times."""
    import signal

    for _ in range(tries):
        pids = find_pids()
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        if not pids:
            return
        time.sleep(1)


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def scene_inputs(width: int, height: int, views: int, depth: int, ref: int = 0) -> dict[str, np.ndarray]:
    """One reference view of the temple scene (its first views-1 pair sources),
    resized to width x height, D linear hypotheses from its cam file
    (interval scaled so that D planes span the file's range); falls back to the
    exporter's synthetic input when ../shared is absent."""
    if not os.path.isdir(TEMPLE):
        from pvamvs.export.onnx_export import example_inputs

        return example_inputs(views, depth, height, width, seed=ref)
    from pvamvs.core.camera import relative_projection
    from pvamvs.core.hypotheses import depth_hypotheses
    from pvamvs.core.onnx_contract import FEATURE_STRIDE
    from pvamvs.runtime.pyramid import base_image, resize_to
    from pvamvs.runtime.scene_loader import load_scene

    scene = load_scene(TEMPLE)
    pairs = scene.pairs[ref]
    ids = [ref] + [pairs[i % len(pairs)] for i in range(views - 1)]  # fewer sources cycle, as pva-infer does
    imgs, cams = [], []
    for v in ids:
        img, cam = resize_to(*base_image(scene.views[v]), width, height)
        imgs.append(img)
        cams.append(cam)
    file_planes = cams[0].depth_num or 192
    hyp = depth_hypotheses(cams[0], depth, "linear", interval_scale=file_planes / depth if depth < file_planes else 1.0)
    feat = [c.scaled(1.0 / FEATURE_STRIDE) for c in cams]
    rel = [relative_projection(feat[0], c) for c in feat[1:]]
    return {
        "images": np.stack([im.transpose(2, 0, 1) for im in imgs])[None].astype(np.float32),
        "src_rot": np.stack([r for r, _ in rel])[None].astype(np.float32),
        "src_trans": np.stack([t for _, t in rel])[None].astype(np.float32),
        "depth_values": np.asarray(hyp, dtype=np.float32)[None],
    }


def count_gflop(arch_ckpt: str, width: int, height: int, views: int, depth: int) -> dict[str, float]:
    """Convolution GFLOP (2 x MAC) of one forward at width x height.

    Counted with forward hooks on a run at a quarter of the area (every conv's
    output scales with H*W, so the count scales exactly). ``dense`` counts a
    transposed conv as a conv over its output (the convention of
    ../shared/golden/README.md's perf_cpu table); ``real`` counts the MACs it
    really does (input voxels x kernel x Cin x Cout).
    """
    import torch

    from pvamvs.models.checkpoint import load_checkpoint

    net, _, _ = load_checkpoint(arch_ckpt)
    net.eval()
    w, h = max(32, width // 2 // 32 * 32), max(32, height // 2 // 32 * 32)
    scale = (width * height) / (w * h)
    totals = {"dense": 0.0, "real": 0.0}

    def hook(mod, inp, out):
        k = int(np.prod(mod.kernel_size))
        cin = mod.in_channels // mod.groups
        if isinstance(mod, (torch.nn.ConvTranspose2d, torch.nn.ConvTranspose3d)):
            totals["dense"] += 2.0 * out.numel() * k * cin * 1.0 * (mod.out_channels / out.shape[1])
            totals["real"] += 2.0 * inp[0].numel() / inp[0].shape[1] * k * mod.in_channels * mod.out_channels
        else:
            flops = 2.0 * out.numel() * k * cin
            totals["dense"] += flops
            totals["real"] += flops

    handles = [m.register_forward_hook(hook) for m in net.modules() if isinstance(m, torch.nn.modules.conv._ConvNd)]
    feeds = _synthetic(w, h, views, depth)
    with torch.no_grad():
        net(*(torch.from_numpy(feeds[k]) for k in ("images", "src_rot", "src_trans", "depth_values")))
    for hd in handles:
        hd.remove()
    return {k: v * scale / 1e9 for k, v in totals.items()}


def export_model(ckpt: str, views: int, depth: int, path: str, formulation: str) -> None:
    """Export ``ckpt`` with N=``views`` and one level of ``depth`` planes in the given
    graph formulation ("planes" or "reference")."""
    from pvamvs.core.digest import file_sha256 as sha256_of
    from pvamvs.export.onnx_export import export_onnx
    from pvamvs.models.checkpoint import load_checkpoint

    net, _, _ = load_checkpoint(ckpt)
    export_onnx(net, path, views, (depth,), source_sha256=sha256_of(ckpt), formulation=formulation)


def _synthetic(width, height, views, depth):
    from pvamvs.export.onnx_export import example_inputs

    return example_inputs(views, depth, height, width)


def run_worker(script: str, worker_args: list[str], python: str | None = None, timeout: float | None = None) -> dict:
    """Run ``script --worker ...`` in a fresh process; return its last JSON line."""
    cmd = [python or sys.executable, script, *worker_args]
    env = dict(os.environ)
    env.setdefault("PYTHONPATH", "")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        tail = proc.stderr.strip().splitlines()[-5:]
        return {"error": f"exit {proc.returncode}: " + " | ".join(tail)}
    return json.loads(lines[-1])


def timed(fn, repeat: int) -> list[float]:
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def fmt_table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [header] + rows) for i in range(len(header))]
    line = lambda r: "| " + " | ".join(str(c).ljust(w) for c, w in zip(r, widths)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(header), sep] + [line(r) for r in rows])


def rss_mib() -> float:
    """This process's resident memory now (MiB), from /proc/self/statm."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def random_views(seed: int, n: int, w: int, h: int, d: int, far: float):
    """One reference view's ``infer`` arguments: n random images, cameras stepping
    sideways, d hypotheses from 1 to ``far``."""
    from pvamvs.core.camera import Camera

    rng = np.random.default_rng(seed)
    images = [rng.random((h, w, 3), dtype=np.float32) for _ in range(n)]
    K = np.array([[0.9 * w, 0, w / 2], [0, 0.9 * w, h / 2], [0, 0, 1.0]])
    cams = []
    for i in range(n):
        E = np.eye(4)
        E[0, 3] = -0.05 * i
        cams.append(Camera(K, E, 1.0, 0.01, d))
    return images, cams, np.linspace(1.0, far, d, dtype=np.float32)
