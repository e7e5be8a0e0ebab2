"""Replace the placeholders of :mod:`pvamvs.models.traced_loops` by ONNX ``Scan``
and ``Loop`` nodes whose bodies are the steps, each traced once on its own.

A body is traced with every axis of its inputs and outputs dynamic; its outer
inputs then become references to the main graph's tensors (ONNX subgraphs see
their parent's names), everything else in it is renamed under the loop's tag
so that names stay unique across the model (its weights stay in it).
"""
from __future__ import annotations

import io

import onnx
import torch
from onnx import helper

from pvamvs.models.traced_loops import PLACEHOLDER, PLACEHOLDER_DOMAIN, LoopBody, LoopSpec


def _tag(node: onnx.NodeProto) -> str | None:
    if node.op_type != PLACEHOLDER or node.domain != PLACEHOLDER_DOMAIN:
        return None
    return next((a.s.decode() for a in node.attribute if a.name == "tag"), "")


def trace_body(spec: LoopSpec, owner: torch.nn.Module, opset: int) -> onnx.GraphProto:
    """The step as a graph; inputs named j/x, s*, o* and outputs r* (see LoopBody)."""
    n, ex = spec.n_state, spec.example
    if spec.kind == "scan":
        names_in = [f"s{i}" for i in range(n)] + ["x"] + [f"o{i}" for i in range(len(ex) - n - 1)]
    else:
        names_in = ["j"] + [f"s{i}" for i in range(n)] + [f"o{i}" for i in range(len(ex) - n - 1)]
    body = LoopBody(spec, owner).eval()
    with torch.no_grad():
        outs = body(*ex)
    names_out = [f"r{i}" for i in range(len(outs))]
    dynamic = {name: {a: f"{name}_{a}" for a in range(t.dim())} for name, t in list(zip(names_in, ex)) + list(zip(names_out, outs))}
    buf = io.BytesIO()
    torch.onnx.export(
        body, ex, buf, input_names=names_in, output_names=names_out, dynamic_axes=dynamic,
        opset_version=opset, dynamo=False, do_constant_folding=True,
    )
    graph = onnx.load_from_string(buf.getvalue()).graph
    if [i.name for i in graph.input] != names_in:
        raise RuntimeError(f"the traced body of {spec.tag} has inputs {[i.name for i in graph.input]}, expected {names_in}")
    return graph


def _any_shape(vi: onnx.ValueInfoProto) -> onnx.ValueInfoProto:
    t = vi.type.tensor_type
    return helper.make_tensor_value_info(vi.name, t.elem_type, [None] * len(t.shape.dim))


def _graft(body: onnx.GraphProto, outer_names: dict[str, str], prefix: str) -> None:
    """Rename ``body`` in place: outer inputs to the parent's names, the rest
    (its weights included) under ``prefix``."""

    def rename(name: str) -> str:
        return name if name == "" else outer_names.get(name, prefix + name)

    for node in body.node:
        node.input[:] = [rename(x) for x in node.input]
        node.output[:] = [rename(x) for x in node.output]
        node.name = prefix + node.name
    for vi in list(body.input) + list(body.output):
        vi.name = rename(vi.name)
    # The body keeps its weights: onnxruntime gives a subgraph's convs its
    # blocked-layout (NCHWc) kernels only for initializers of that subgraph.
    for init in body.initializer:
        init.name = rename(init.name)
    del body.value_info[:]


def insert_loops(model: onnx.ModelProto, specs: list[LoopSpec], owner: torch.nn.Module, opset: int) -> onnx.ModelProto:
    """``model`` with each placeholder replaced by its Scan or Loop."""
    by_tag = {s.tag: s for s in specs}
    graph = model.graph
    at = 0
    while at < len(graph.node):
        node = graph.node[at]
        tag = _tag(node)
        if tag is None:
            at += 1
            continue
        if tag not in by_tag:
            raise RuntimeError(f"no traced step for the loop placeholder {tag!r}")
        spec = by_tag[tag]
        n = spec.n_state
        first, rest = node.input[0], list(node.input[1:])
        outer, init_states = rest[:len(rest) - n], rest[len(rest) - n:]
        body = trace_body(spec, owner, opset)
        names = [i.name for i in body.input]
        prefix = f"{tag}/"
        _graft(body, dict(zip(names[n + 1:], outer)), prefix)
        inputs = [_any_shape(vi) for vi in body.input[:n + 1]]
        outputs = [_any_shape(vi) for vi in body.output]
        if spec.kind == "loop":  # (iteration, condition, *states) -> (condition, *states)
            cond_in, cond_out = prefix + "cond_in", prefix + "cond_out"
            body.node.append(helper.make_node("Identity", [cond_in], [cond_out], name=prefix + "cond"))
            inputs.insert(1, helper.make_tensor_value_info(cond_in, onnx.TensorProto.BOOL, []))
            outputs.insert(0, helper.make_tensor_value_info(cond_out, onnx.TensorProto.BOOL, []))
        del body.input[:]
        body.input.extend(inputs)
        del body.output[:]
        body.output.extend(outputs)
        body.name = tag
        # make_node copies the body: it must be complete here
        if spec.kind == "scan":
            new_nodes = [helper.make_node(
                "Scan", init_states + [first], list(node.output), name=tag,
                body=body, num_scan_inputs=1, scan_input_axes=[1],
            )]
        else:
            trips = prefix + "trip_count"
            new_nodes = [
                helper.make_node("Size", [first], [trips], name=prefix + "trips"),
                helper.make_node("Loop", [trips, ""] + init_states, list(node.output), name=tag, body=body),
            ]
        graph.node.remove(node)
        for k, new in enumerate(new_nodes):
            graph.node.insert(at + k, new)
        at += len(new_nodes)
        # the tracer's types for the placeholder's outputs carry the trace's sizes
        drop = set(node.output)
        value_info = [vi for vi in graph.value_info if vi.name not in drop]
        del graph.value_info[:]
        graph.value_info.extend(value_info)
    kept_ops = [op for op in model.opset_import if op.domain != PLACEHOLDER_DOMAIN]
    del model.opset_import[:]
    model.opset_import.extend(kept_ops)
    return model
