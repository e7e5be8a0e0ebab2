"""Which file of an exported model a provider loads: the formulation that suits it.

``pva-export --graph both`` writes ``NAME.onnx`` (the "planes" formulation, tuned
for CPUs) and ``NAME.reference.onnx`` beside it (the plain 3D-volume graph, for
GPUs). Given either file, a provider whose preferred formulation
(:func:`pvamvs.runtime.providers.preferred_graph`) is the other one loads the
other file, when it is there and is the same model (same source checkpoint,
architecture, N, D and precision). A file whose ``pva.graph`` is missing (an
export from before it was recorded) counts as "planes".
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from pvamvs.core.errors import InputError
from pvamvs.core.onnx_contract import GRAPHS, companion_path
from pvamvs.core.onnx_file import inspect_onnx_file
from pvamvs.runtime.providers import DEFAULT_GRAPH, preferred_graph

__all__ = ["GRAPH_CHOICES", "GraphChoice", "choose_graph", "companion_path"]
GRAPH_CHOICES = ("auto", *GRAPHS)
# metadata two files must share to be one model in two formulations
SAME_MODEL_KEYS = ("pva.arch", "pva.views", "pva.depths", "pva.cost_sign", "pva.source_sha256", "pva.precision")


@dataclass(frozen=True)
class GraphChoice:
    path: str  # the file to load
    graph: str  # its formulation
    precision: str  # "fp32" or "fp16"
    note: str  # why, for describe() and the summary


def graph_of(meta: dict[str, str]) -> str:
    return meta.get("pva.graph", DEFAULT_GRAPH)


def precision_of(meta: dict[str, str]) -> str:
    return meta.get("pva.precision", "fp32")


def choose_graph(path: str, provider_name: str, wanted: str = "auto") -> GraphChoice:
    """The file ``provider_name`` runs for the model ``path`` (already checked by
    :func:`inspect_onnx_file`). ``wanted``: "auto" (the provider's preferred
    formulation when its file is there, else ``path`` as it is), or "planes" /
    "reference" (that formulation or an error naming the missing file)."""
    if wanted not in GRAPH_CHOICES:
        raise InputError(None, f"unknown graph {wanted!r} (choose {', '.join(GRAPH_CHOICES)})")
    meta = inspect_onnx_file(path).metadata
    have = graph_of(meta)
    want = preferred_graph(provider_name) if wanted == "auto" else wanted
    why = f"preferred on {provider_name}" if wanted == "auto" else "asked for"
    if have == want:
        return GraphChoice(path, have, precision_of(meta), f"{have} ({why})")
    other = companion_path(path, want)
    if os.path.isfile(other) and os.path.abspath(other) != os.path.abspath(path):
        other_meta = inspect_onnx_file(other).metadata
        if graph_of(other_meta) == want and all(other_meta.get(k) == meta.get(k) for k in SAME_MODEL_KEYS):
            return GraphChoice(other, want, precision_of(other_meta), f"{want} from {os.path.basename(other)} ({why})")
        if wanted != "auto":
            raise InputError(other, f"not the {want} graph of {os.path.basename(path)} (its pva.* metadata differs)")
    elif wanted != "auto":
        raise InputError(path, f"no {want} graph beside it (expected {os.path.basename(other)}; pva-export --graph both writes it)")
    return GraphChoice(path, have, precision_of(meta), f"{have} ({want} is preferred on {provider_name}; no {os.path.basename(other)} beside the model)")
