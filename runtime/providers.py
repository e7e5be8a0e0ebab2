"""Which onnxruntime execution providers a run asks for: the provider policy, in one place.

Also which of a model's graph formulations suits each provider (:func:`preferred_graph`)
and where TensorRT keeps its engines (:func:`session_providers`).
"""
from __future__ import annotations

import os
from typing import Any

from pvamvs.core.errors import InputError

PROVIDERS = {
    "cpu": "CPUExecutionProvider",
    "cuda": "CUDAExecutionProvider",
    "openvino": "OpenVINOExecutionProvider",
    "tensorrt": "TensorrtExecutionProvider",
}
CPU = PROVIDERS["cpu"]
CUDA = PROVIDERS["cuda"]
TENSORRT = PROVIDERS["tensorrt"]
GPU_PROVIDERS = (CUDA, TENSORRT)

# The graph each provider gets (pva.graph of the file it loads). "planes" unrolls
# the cost volume into depth chunks of 2D convs (tens of thousands of small
# nodes): right for CPU caches, but one kernel launch per node on a GPU, and a
# TensorRT engine that takes very long to build. "reference" is the plain 3D
# volume graph: few large Conv3d nodes, which cuDNN and TensorRT run well.
# bench/bench_gpu.py times both on a GPU (docs/gpu.md).
PREFERRED_GRAPH = {CUDA: "reference", TENSORRT: "reference"}
DEFAULT_GRAPH = "planes"


def choose_providers(provider: str = "auto") -> list[str]:
    """``auto``: CUDA when this onnxruntime offers it, else CPU. TensorRT only
    when asked for (its first run builds an engine, minutes); it falls back to
    CUDA, then CPU, for nodes it does not take."""
    import onnxruntime as ort

    available = ort.get_available_providers()
    if provider == "auto":
        return [CUDA, CPU] if CUDA in available else [CPU]
    name = PROVIDERS.get(provider)
    if name is None:
        raise InputError(None, f"unknown provider {provider!r} (choose auto, {', '.join(PROVIDERS)})")
    if name not in available:
        raise InputError(None, f"provider {provider} is not available in this onnxruntime (has: {', '.join(available)})")
    if name == CPU:
        return [name]
    if name == TENSORRT and CUDA in available:
        return [name, CUDA, CPU]
    return [name, CPU]


def preferred_graph(provider_name: str) -> str:
    """The formulation ("planes" or "reference") that runs fastest on a provider."""
    return PREFERRED_GRAPH.get(provider_name, DEFAULT_GRAPH)


def is_gpu(provider_name: str) -> bool:
    return provider_name in GPU_PROVIDERS


def tensorrt_cache_dir(cache_dir: str | None) -> str | None:
    """``CACHE/trt``: TensorRT's engine and timing caches (one folder; TensorRT
    names each engine by the subgraph, its shapes and the GPU)."""
    return os.path.join(cache_dir, "trt") if cache_dir else None


def session_providers(names: list[str], cache_dir: str | None) -> list[Any]:
    """``names`` as onnxruntime's ``providers`` argument: TensorRT with its engine
    cache in the user cache folder (:mod:`runtime.session_cache`), so that a second
    run loads the engine instead of building it again; CUDA with an arena that
    grows by what is asked for; the others as they are."""
    trt_dir = tensorrt_cache_dir(cache_dir)
    out: list[Any] = []
    for name in names:
        if name == TENSORRT and trt_dir:
            try:
                os.makedirs(trt_dir, exist_ok=True)
            except OSError:  # a read-only home: build the engine every run
                out.append(name)
                continue
            out.append((name, {
                "trt_engine_cache_enable": "True", "trt_engine_cache_path": trt_dir,
                "trt_timing_cache_enable": "True", "trt_timing_cache_path": trt_dir,
            }))
        elif name == CUDA:
            # grow the memory arena by what is asked for, not to the next power of
            # two: the volumes are hundreds of MB each, doubling would waste GBs
            out.append((name, {"arena_extend_strategy": "kSameAsRequested"}))
        else:
            out.append(name)
    return out


def provider_names(providers: list[Any]) -> list[str]:
    """Names of a ``providers`` list that may hold (name, options) pairs."""
    return [p[0] if isinstance(p, tuple) else p for p in providers]
