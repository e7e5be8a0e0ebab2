"""Recover a torch checkpoint from an exported ONNX model (the "planes" graph).

    python training/recover_from_onnx.py MODEL.onnx -o RECOVERED.ckpt [--check]

The exporter keeps many parameters under their own names but rewrites the
regulariser's 3D convs as stacked 2D-conv taps (scaled by the aggregation's
gain where the cost volume feeds them), its transposed convs as per-tap
slices, the feature net's GroupNorm biases as reshaped Add constants and the
voxel gate's BatchNorm folded into its 1x1x1 convs. Rather than spell those
rules out (and follow every change of the exporter), the map is learnt: a
model of the same config whose every parameter element holds a distinct
integer id is traced through the same export path, and each id is found in
the traced initializers (as the id, or the id times one of a few exact
scales). The target file's initializers are then read back through that map.

The gate's BatchNorm cannot be unfolded (its statistics and affine are one
scale and shift after folding): the recovered gate convs hold the folded
weight and bias and the BatchNorm is the identity in eval mode. Train such a
model with the gate's BatchNorm kept in eval mode (``pva-train --bn-eval``).

``--check`` exports the recovered checkpoint again (``export_onnx``, same N, D,
formulation and format) and compares its depth and confidence with the
target file's on example inputs in onnxruntime.
"""
from __future__ import annotations

import argparse
import os
import sys

import numpy as np
import onnx
import torch
import torch.nn as nn
from onnx import numpy_helper

from pvamvs.core.errors import InputError
from pvamvs.core.onnx_contract import CACHED_FEATURES, FEATURE_GIVEN, INPUTS, OUTPUTS
from pvamvs.export.onnx_export import _CachedGraph, _trace, example_inputs, with_input_defaults, with_torch_reshape
from pvamvs.models.checkpoint import save_checkpoint
from pvamvs.models.config import ModelConfig
from pvamvs.models.layers import export_formulation
from pvamvs.models.network import DepthNet

# ids live in [BASE, 2 * BASE): an id times a scale below never lands in the
# range of another scale, and every id and scaled id is an exact float32
BASE = 2 ** 21
SCALES = (1.0, -1.0, 0.25, -0.25, 0.5, -0.5, 0.125, -0.125, 2.0, -2.0, 4.0, -4.0)


def config_from_onnx(model: onnx.ModelProto) -> ModelConfig:
    meta = {p.key: p.value for p in model.metadata_props}
    try:
        return ModelConfig(
            arch=meta["pva.arch"],
            views=int(meta["pva.views"]),
            depths=tuple(int(d) for d in meta["pva.depths"].split(",")),
            cost_sign=int(meta["pva.cost_sign"]),
            depth_sampling=meta["pva.depth_sampling"],
        )
    except KeyError as e:
        raise ValueError(f"no {e.args[0]} in the metadata (not a pvamvsnet export)") from None


def _gate_norms(net: DepthNet) -> list[nn.BatchNorm3d]:
    gate = net.volumegate
    return [] if gate is None else [m for m in gate.modules() if isinstance(m, nn.BatchNorm3d)]


def all_initializers(graph: onnx.GraphProto) -> list[onnx.TensorProto]:
    """A graph's constant tensors: its initializers, its Constant nodes' values
    (weights that the exporter computed outside the trace enter that way), then
    those of its nodes' subgraphs (Scan and Loop bodies keep their weights),
    depth first in node order."""
    out = list(graph.initializer)
    for node in graph.node:
        for a in node.attribute:
            if node.op_type == "Constant" and a.name == "value":
                t = onnx.TensorProto()
                t.CopyFrom(a.t)
                t.name = node.output[0]
                out.append(t)
    for node in graph.node:
        for a in node.attribute:
            if a.type == onnx.AttributeProto.GRAPH:
                out += all_initializers(a.g)
    return out


def traced_initializers(net: DepthNet, views: int, depth: int, feature_cache: bool = True, loops: bool = True) -> list[tuple[str, np.ndarray]]:
    """The initializers of ``net`` traced as ``export_onnx`` traces it (planes
    formulation; format 2 with ``feature_cache``; ``loops``: kept as Scan/Loop,
    as files are exported now, or unrolled, as earlier files were), without its
    verification (an id-valued model has no meaningful outputs)."""
    from pvamvs.export.onnx_export import _Graph

    net = net.eval()
    feeds = example_inputs(views, depth, 128, 160)
    dynamic = {
        "images": {0: "B", 3: "H", 4: "W"}, "src_rot": {0: "B"}, "src_trans": {0: "B"}, "depth_values": {0: "B"},
        "depth": {0: "B", 1: "H/4", 2: "W/4"}, "confidence": {0: "B", 1: "H/4", 2: "W/4"},
    }
    net.static_depth = depth
    net.traced_loops = [] if loops else None
    try:
        with torch.no_grad(), export_formulation("planes"):
            args = tuple(torch.from_numpy(feeds[k]) for k in INPUTS)
            if feature_cache:
                feats = net.features(args[0])
                given = torch.zeros(views, dtype=torch.bool)
                given[1::2] = True
                dynamic[CACHED_FEATURES] = {0: "B", 3: "H/4", 4: "W/4"}
                model = _trace(_CachedGraph(net), args + (feats, given), list(INPUTS) + [CACHED_FEATURES, FEATURE_GIVEN],
                               list(OUTPUTS) + ["features"], dynamic, net.traced_loops)
                model = with_input_defaults(with_torch_reshape(model), {
                    CACHED_FEATURES: np.zeros((1, views, feats.shape[2], 1, 1), np.float32),
                    FEATURE_GIVEN: np.zeros(views, bool),
                })
            else:
                model = _trace(_Graph(net), args, list(INPUTS), list(OUTPUTS), dynamic, net.traced_loops)
    finally:
        net.static_depth = None
        net.traced_loops = None
    return [(i.name, numpy_helper.to_array(i)) for i in all_initializers(model.graph)]


def _id_model(config: ModelConfig) -> tuple[DepthNet, dict[str, tuple[int, tuple[int, ...]]]]:
    """A model whose float parameters hold distinct integer ids (the gate's
    BatchNorm an exact identity, eps 0, so that folding keeps the ids)."""
    net = DepthNet(config)
    bns = _gate_norms(net)
    skip = {id(p) for bn in bns for p in bn.parameters()}
    ranges = {}
    nxt = BASE
    with torch.no_grad():
        for bn in bns:
            bn.weight.fill_(1.0)
            bn.bias.zero_()
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0)
            bn.eps = 0.0
        for name, p in net.named_parameters():
            if id(p) in skip:
                continue
            n = p.numel()
            p.copy_(torch.arange(nxt, nxt + n, dtype=torch.float64).reshape(p.shape).float())
            ranges[name] = (nxt, tuple(p.shape))
            nxt += n
    if nxt >= 2 * BASE:
        raise ValueError(f"{nxt - BASE} parameters: more than the id range holds")
    return net, ranges


def learn_map(config: ModelConfig, feature_cache: bool = True, loops: bool = True) -> list[tuple[str, tuple, np.ndarray, np.ndarray, np.ndarray]]:
    """For each traced float initializer (name, shape, flat positions, parameter
    ids, scales): element ``pos`` of the initializer equals ``scale * theta[id - BASE]``."""
    net, _ = _id_model(config)
    out = []
    for name, arr in traced_initializers(net, config.views, config.depths[0], feature_cache, loops):
        if arr.dtype != np.float32:
            continue
        flat = arr.astype(np.float64).ravel()
        pos, ids, scales = [], [], []
        for s in SCALES:
            v = flat / s
            hit = (v >= BASE) & (v < 2 * BASE) & (v == np.round(v))
            idx = np.nonzero(hit)[0]
            pos.append(idx)
            ids.append(v[idx].astype(np.int64))
            scales.append(np.full(len(idx), s))
        out.append((name, arr.shape, np.concatenate(pos), np.concatenate(ids), np.concatenate(scales)))
    return out


def recover_state(target: onnx.ModelProto, config: ModelConfig, feature_cache: bool = True) -> tuple[dict, dict]:
    """The state_dict (checkpoint keys) of ``target``'s weights, and a report
    (worst disagreement between repeated occurrences of one parameter)."""
    floats = [(i.name, numpy_helper.to_array(i)) for i in all_initializers(target.graph) if i.data_type == onnx.TensorProto.FLOAT]
    has_loops = any(n.op_type in ("Scan", "Loop") for n in target.graph.node)
    net, ranges = _id_model(config)
    total = sum(int(np.prod(shape)) for _, shape in ranges.values())
    theta = np.full(total, np.nan)
    spread = 0.0
    mapping = learn_map(config, feature_cache, has_loops)
    for name, arr, pos, ids, scales in _pair(mapping, floats):
        arr = arr.astype(np.float64).ravel()
        vals = arr[pos] / scales
        k = ids - BASE
        seen = ~np.isnan(theta[k])
        if seen.any():
            spread = max(spread, float(np.max(np.abs(theta[k][seen] - vals[seen]))))
        theta[k] = vals
    lost = [n for n, (start, shape) in ranges.items() if np.isnan(theta[start - BASE:start - BASE + int(np.prod(shape))]).any()]
    if lost:
        raise ValueError(f"parameters not found in the file: {', '.join(lost[:6])}")
    with torch.no_grad():
        params = dict(net.named_parameters())
        for name, (start, shape) in ranges.items():
            a = theta[start - BASE:start - BASE + int(np.prod(shape))].reshape(shape)
            params[name].copy_(torch.from_numpy(a).float())
        for bn in _gate_norms(net):
            # identity in eval mode with torch's default eps
            bn.eps = 1e-5
            bn.running_mean.zero_()
            bn.running_var.fill_(1.0)
            bn.weight.fill_(float(np.sqrt(1.0 + bn.eps)))
            bn.bias.zero_()
    net.recovered_spread = spread  # type: ignore[attr-defined]
    return net.state_dict_for_checkpoint(), {"parameters": total, "repeat_spread": spread}


def _pair(mapping: list, floats: list[tuple[str, np.ndarray]]):
    """Each traced initializer with the file's: by name when the file has them
    all, else by position (the generated ``onnx::*`` names are numbered by the
    whole graph, so they differ between exporter versions while the list of
    constants does not), provided the shapes agree one to one. A traced
    constant that holds no parameter (a row of ones that a newer exporter
    multiplies by) may be missing from an older file: it is skipped."""
    by_name = dict(floats)
    if all(m[0] in by_name and by_name[m[0]].shape == m[1] for m in mapping):
        return [(m[0], by_name[m[0]], *m[2:]) for m in mapping]
    pairs, j = [], 0
    for m in mapping:
        if j < len(floats) and floats[j][1].shape == m[1]:
            pairs.append((m[0], floats[j][1], *m[2:]))
            j += 1
        elif len(m[2]):  # a constant that holds parameters must be in the file
            break
    else:
        if j == len(floats):
            return pairs
    raise ValueError(f"its {len(floats)} float constants do not match this exporter's {len(mapping)} "
                     "for the same config (exported by an incompatible version)")


def recovered_model(path: str) -> tuple[DepthNet, dict]:
    """The model in ``path`` as a torch :class:`DepthNet` (eval mode) and a report.
    Raises ValueError when the file is not a pvamvsnet planes export."""
    try:
        target = onnx.load(path)
    except Exception as e:  # a truncated or foreign file: protobuf's DecodeError and kin
        raise ValueError(f"not an ONNX model ({type(e).__name__})") from None
    config = config_from_onnx(target)
    meta = {p.key: p.value for p in target.metadata_props}
    if meta.get("pva.graph", "planes") != "planes":
        raise ValueError(f"graph {meta.get('pva.graph')!r}: only the planes formulation is supported")
    state, report = recover_state(target, config, feature_cache=int(meta.get("pva.format", "1")) >= 2)
    net = DepthNet(config)
    net.load_checkpoint_state(state)
    report["fusion_conf"] = float(meta["pva.fusion_conf"]) if "pva.fusion_conf" in meta else None
    return net.eval(), report


def compare_files(a: str, b: str, views: int, depth: int, sizes=((96, 128), (128, 160))) -> dict:
    """Max relative depth and max absolute confidence difference of two ONNX files on example inputs."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    sa = ort.InferenceSession(a, opts, providers=["CPUExecutionProvider"])
    sb = ort.InferenceSession(b, opts, providers=["CPUExecutionProvider"])
    worst = {"depth_max_rel": 0.0, "depth_median_rel": 0.0, "confidence_max_abs": 0.0}
    for seed, (h, w) in enumerate(sizes):
        feeds = example_inputs(views, depth, h, w, seed=seed + 3)
        da, ca = sa.run(list(OUTPUTS), feeds)[:2]
        db, cb = sb.run(list(OUTPUTS), feeds)[:2]
        rel = np.abs(da - db) / np.maximum(np.abs(da), 1e-12)
        worst["depth_max_rel"] = max(worst["depth_max_rel"], float(rel.max()))
        worst["depth_median_rel"] = max(worst["depth_median_rel"], float(np.median(rel)))
        worst["confidence_max_abs"] = max(worst["confidence_max_abs"], float(np.abs(ca - cb).max()))
    return worst


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="recover_from_onnx.py", description=__doc__.split("\n\n")[0])
    p.add_argument("onnx_file")
    p.add_argument("-o", "--out", required=True, help="checkpoint to write (not overwritten unless --overwrite)")
    p.add_argument("--check", action="store_true", help="re-export and compare outputs with the file")
    p.add_argument("--overwrite", action="store_true")
    args = p.parse_args(argv)
    try:
        if not os.path.isfile(args.onnx_file):
            raise InputError(args.onnx_file, "no such file")
        if os.path.exists(args.out) and not args.overwrite:
            raise InputError(args.out, "exists (give --overwrite to replace it)")
        try:
            net, report = recovered_model(args.onnx_file)
        except ValueError as e:
            raise InputError(args.onnx_file, str(e)) from None
    except InputError as e:
        print(f"recover_from_onnx.py: error: {e}", file=sys.stderr)
        return 2
    save_checkpoint(args.out, net, epoch=0, recovered_from=os.path.basename(args.onnx_file), fusion_conf=report["fusion_conf"])
    print(f"{args.out}: {report['parameters']} parameters (repeats agree to {report['repeat_spread']:.1e})")
    if args.check:
        import tempfile

        from pvamvs.export.onnx_export import export_onnx

        cfg = net.config
        with tempfile.TemporaryDirectory() as tmp:
            again = os.path.join(tmp, "again.onnx")
            export_onnx(net, again, cfg.views, cfg.depths, fusion_conf=report["fusion_conf"])
            worst = compare_files(args.onnx_file, again, cfg.views, cfg.depths[0])
        print("re-exported vs file: depth max rel {depth_max_rel:.2e}, median rel {depth_median_rel:.2e}, "
              "confidence max abs {confidence_max_abs:.2e}".format(**worst))
    return 0


if __name__ == "__main__":
    sys.exit(main())
