"""onnxruntime's optimised graph, kept in a user cache so that start-up is paid once.

Creating a session on an exported model spends most of its time optimising the
graph. The graph optimised up to onnxruntime's layout pass is saved on the first
run, and the sessions of that run and the next ones are made from it (only the
layout pass is left to do): the same kernels, the same outputs bit for bit. For the
graphs with their loops kept that saves 0.67 -> 0.26 CPU s; for an unrolled graph
(tens of thousands of nodes) most of its start-up.

The cache file is named by what makes it valid: the model file's SHA-256, the
providers, the onnxruntime version and this CPU (the optimiser's layout choices
depend on its vector extensions). It is written under a temporary name and
renamed, so a crash never leaves half a file; one that fails to load is ignored
and replaced. ``PVA_CACHE_DIR`` chooses the folder (default
``$XDG_CACHE_HOME/pvamvsnet`` or ``~/.cache/pvamvsnet``); ``PVA_CACHE_DIR=off``
turns caching off.

On a GPU the graph is not saved: a graph optimised for CUDA holds the
host/device copy nodes onnxruntime inserted, and fails to load again (the
reference graph GPUs run has a few thousand nodes and optimises in seconds).
With TensorRT, TensorRT's own engine cache, in ``CACHE/trt``
(:func:`pvamvs.runtime.providers.session_providers`), saves the engine build instead.
"""
from __future__ import annotations

import hashlib
import os
import platform
import tempfile
from typing import Any

CACHE_ENV = "PVA_CACHE_DIR"


def default_cache_dir() -> str | None:
    """The cache folder, or None when caching is off."""
    chosen = os.environ.get(CACHE_ENV)
    if chosen is not None:
        return None if chosen.strip().lower() in ("", "off", "0", "none") else chosen
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "pvamvsnet")


def _cpu_fingerprint() -> str:
    flags = ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith(("flags", "Features")):
                    flags = line
                    break
    except OSError:
        pass
    return f"{platform.machine()}|{platform.processor()}|{flags}"


def cache_key(model_sha256: str, providers: list[str], ort_version: str) -> str:
    text = "|".join([model_sha256, ",".join(providers), ort_version, _cpu_fingerprint()])
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def create_session(ort: Any, path: str, model_sha256: str, options: Any, providers: list[Any], cache_dir: str | None) -> tuple[Any, str]:
    """An InferenceSession on ``path``; returns it and where its graph came from
    (``"cache"``, ``"optimised, cached"``, ``"optimised"`` or, with TensorRT,
    ``"TensorRT engine cache"``). ``providers`` as onnxruntime takes them (names,
    or (name, options) pairs)."""
    names = [p[0] if isinstance(p, tuple) else p for p in providers]
    if names[0] == "CUDAExecutionProvider":
        return ort.InferenceSession(path, options, providers=providers), "optimised; not cached on a GPU"
    if "TensorrtExecutionProvider" in names:
        if not cache_dir:
            return ort.InferenceSession(path, options, providers=providers), "TensorRT engine built"
        before = _listing(os.path.join(cache_dir, "trt"))
        session = ort.InferenceSession(path, options, providers=providers)
        built = _listing(os.path.join(cache_dir, "trt")) - before
        return session, ("TensorRT engine built, cached" if built else "TensorRT engine cache")
    if not cache_dir:
        return ort.InferenceSession(path, options, providers=providers), "optimised"
    folder = os.path.join(cache_dir, "ort")
    cached = os.path.join(folder, cache_key(model_sha256, names, ort.__version__) + ".onnx")
    if os.path.isfile(cached):
        try:
            return ort.InferenceSession(cached, options, providers=providers), "cache"
        except Exception:  # a damaged or foreign file: rebuild it below
            _remove(cached)
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".", suffix=".onnx.part", dir=folder)
        os.close(fd)
    except OSError:  # a read-only home or a full disk: run without the cache
        return ort.InferenceSession(path, options, providers=providers), "optimised"
    saving = _copy_options(ort, options)
    saving.optimized_model_filepath = tmp
    # Saved before the layout (NCHWc) pass, which the cached graph gets at load:
    # after it, onnxruntime writes a graph with loops that it cannot read back
    # (its reorder tensors' names repeat across the Scan and Loop bodies).
    saving.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    try:
        ort.InferenceSession(path, saving, providers=providers)
        if os.path.getsize(tmp) > 0:
            os.replace(tmp, cached)
            return ort.InferenceSession(cached, options, providers=providers), "optimised, cached"
        return ort.InferenceSession(path, options, providers=providers), "optimised"
    except Exception:
        # Saving the optimised graph may be what failed (a full disk, a file-size
        # limit): try once without the cache; a bad model fails here again.
        _remove(tmp)
        return ort.InferenceSession(path, options, providers=providers), "optimised"
    finally:
        _remove(tmp)


def _copy_options(ort: Any, options: Any) -> Any:
    copy = ort.SessionOptions()
    for name in ("intra_op_num_threads", "inter_op_num_threads", "enable_mem_pattern", "log_severity_level",
                 "graph_optimization_level", "execution_mode", "enable_cpu_mem_arena"):
        setattr(copy, name, getattr(options, name))
    return copy


def _listing(folder: str) -> set[str]:
    try:
        return set(os.listdir(folder))
    except OSError:
        return set()


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except OSError:
        pass
