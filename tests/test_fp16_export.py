"""pva-export's GPU outputs: --graph both (the runtime picks per provider),
--precision fp16 (checked by onnx.checker and run by the CPU provider), I/O
binding on both formulations, and bench/bench_gpu.py's dry run."""
from __future__ import annotations

import collections
import os
import subprocess
import sys

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from support import run_cmd  # noqa: E402

from pvamvs.core.onnx_contract import INPUTS, OUTPUTS  # noqa: E402
from pvamvs.export.fp16 import half_nodes, to_fp16  # noqa: E402
from pvamvs.export.onnx_export import FP16_TOLERANCE, compare_outputs, example_inputs, export_onnx  # noqa: E402
from pvamvs.models import ModelConfig, build_model  # noqa: E402
from pvamvs.models.checkpoint import save_checkpoint  # noqa: E402
from pvamvs.runtime.onnx_model import DepthModel  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, "bench"))
from common import random_views  # noqa: E402


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A small released-config model exported by pva-export --graph both, fp32 and fp16."""
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="vamvsnet", views=3, depths=(16,), cost_sign=-1)).eval()
    folder = tmp_path_factory.mktemp("gpu")
    ckpt = folder / "va.ckpt"
    save_checkpoint(ckpt, net, epoch=0)
    run_cmd("pva-export", str(ckpt), "--graph", "both")
    proc = run_cmd("pva-export", str(ckpt), "--graph", "reference", "--precision", "fp16", "-o", str(folder / "va16.reference.onnx"))
    return net, folder, proc.stderr


def test_graph_both_writes_two_files_the_runtime_chooses_between(exported):
    _, folder, _ = exported
    planes, reference = folder / "va.onnx", folder / "va.reference.onnx"
    metas = [{p.key: p.value for p in onnx.load(str(f)).metadata_props} for f in (planes, reference)]
    assert [m["pva.graph"] for m in metas] == ["planes", "reference"]
    assert [m["pva.format"] for m in metas] == ["2", "1"]  # the feature cache is the planes graph's
    assert "pva.precision" not in metas[0]  # fp32 files are as before
    model = DepthModel(planes, provider="cpu", graph="reference")
    assert model.path == str(reference) and not model.caches_features


def test_fp16_file_keeps_the_contract_and_is_fp16_inside(exported):
    _, folder, stderr = exported
    assert "reference graph, fp16: verified against torch" in stderr
    m = onnx.load(str(folder / "va16.reference.onnx"))
    onnx.checker.check_model(m, full_check=True)
    meta = {p.key: p.value for p in m.metadata_props}
    assert meta["pva.precision"] == "fp16" and meta["pva.graph"] == "reference"
    g = m.graph
    assert all(i.type.tensor_type.elem_type == TensorProto.FLOAT for i in g.input if i.name != "feature_given")
    assert all(o.type.tensor_type.elem_type == TensorProto.FLOAT for o in g.output)
    kinds = collections.Counter(t.data_type for t in g.initializer if len(t.dims) == 4 or len(t.dims) == 5)
    assert kinds[TensorProto.FLOAT16] > 0 and kinds[TensorProto.FLOAT] == 0  # every conv weight is fp16
    assert os.path.getsize(folder / "va16.reference.onnx") < 0.7 * os.path.getsize(folder / "va.reference.onnx")


def test_fp16_keeps_geometry_and_softmax_in_fp32(exported):
    _, folder, _ = exported
    src = onnx.load(str(folder / "va.reference.onnx"))
    by_op = collections.defaultdict(set)
    for n, h in zip(src.graph.node, half_nodes(src)):
        by_op[n.op_type].add(h)
    assert by_op["Conv"] == {True}
    for op in ("GridSample", "Softmax", "ReduceSumSquare", "MatMul"):
        assert by_op[op] == {False}, op


def test_fp16_runs_on_the_cpu_provider_close_to_torch(exported):
    net, folder, _ = exported
    model = DepthModel(folder / "va16.reference.onnx", provider="cpu", graph="reference")
    assert model.precision == "fp16" and "fp16" in model.describe()
    feeds = example_inputs(3, 16, 64, 96, seed=3)
    ort_out = model.run(*(feeds[k] for k in INPUTS))
    with torch.no_grad():
        ref = net(*(torch.from_numpy(feeds[k]) for k in INPUTS))
    check = compare_outputs((ref["depth"].numpy(), ref["confidence"].numpy()), ort_out, feeds["depth_values"][0])
    assert check.ok(**FP16_TOLERANCE)
    assert check.depth_median_rel > 1e-6  # it is a different graph, not the fp32 one


def test_to_fp16_of_the_planes_graph_agrees_with_it(exported, tmp_path):
    net, folder, _ = exported
    # the planes graph keeps its loops (Scan/Loop bodies), which the converter refuses ...
    with pytest.raises(ValueError, match="subgraph"):
        to_fp16(onnx.load(str(folder / "va.onnx")))
    # ... and converts once they are unrolled, as pva-export --precision fp16 exports it
    export_onnx(net, tmp_path / "unrolled.onnx", 3, (16,), loops=False)
    src = onnx.load(str(tmp_path / "unrolled.onnx"))
    half = to_fp16(src)
    onnx.checker.check_model(half, full_check=True)
    feeds = example_inputs(3, 16, 64, 96, seed=4)
    run = lambda m: ort.InferenceSession(m.SerializeToString(), providers=["CPUExecutionProvider"]).run(list(OUTPUTS), feeds)  # noqa: E731
    assert compare_outputs(run(src), run(half), feeds["depth_values"][0]).ok(**FP16_TOLERANCE)
    # the format-2 output keeps its type too
    assert [o.type.tensor_type.elem_type for o in half.graph.output] == [TensorProto.FLOAT] * 3


def test_converting_an_onnx_file_and_its_bad_input(exported, tmp_path):
    _, folder, _ = exported
    out = tmp_path / "va-fp16.reference.onnx"
    run_cmd("pva-export", str(folder / "va.reference.onnx"), "--precision", "fp16", "-o", str(out))
    assert {p.key: p.value for p in onnx.load(str(out)).metadata_props}["pva.precision"] == "fp16"
    again = run_cmd("pva-export", str(out), "--precision", "fp16", "-o", str(tmp_path / "x.onnx"), check=False)
    assert again.returncode == 2 and "already fp16" in again.stderr and "Traceback" not in again.stderr
    flags = run_cmd("pva-export", str(folder / "va.onnx"), "--views", "4", "-o", str(tmp_path / "y.onnx"), check=False)
    assert flags.returncode == 2 and "takes only --precision fp16" in flags.stderr
    assert not (tmp_path / "x.onnx").exists() and not (tmp_path / "y.onnx").exists()


@pytest.mark.parametrize("name", ["va.onnx", "va.reference.onnx", "va16.reference.onnx"])
def test_io_binding_equals_plain_runs_on_every_graph(exported, name):
    _, folder, _ = exported
    path = folder / name
    graph = "planes" if name == "va.onnx" else "reference"
    plain = DepthModel(path, provider="cpu", graph=graph)
    bound = DepthModel(path, provider="cpu", graph=graph, io_binding=True)
    images, cams, hyp = random_views(5, 5, 96, 64, 16, 3.0)
    for ids in ([0, 1, 2], [1, 2, 3], [2, 3, 4], [4, 3, 3]):
        a = plain.infer([images[i] for i in ids], [cams[i] for i in ids], hyp)
        b = bound.infer([images[i] for i in ids], [cams[i] for i in ids], hyp)
        assert np.array_equal(a.depth, b.depth) and np.array_equal(a.confidence, b.confidence)
    assert bound.feature_stats == plain.feature_stats


def test_bench_gpu_dry_run_checks_itself():
    env = dict(os.environ, PYTHONPATH="")
    proc = subprocess.run([sys.executable, os.path.join(REPO, "bench", "bench_gpu.py"), "--dry-run", "--impl", "torch,cuda,cuda-fp16,tensorrt",
                           "--calls", "1"], capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = proc.stdout
    assert "DRY RUN (--dry-run given)" in out and "skipped tensorrt: no GPU in a dry run" in out
    rows = [ln for ln in out.splitlines() if ln.startswith("| 96x64")]
    assert [r.split("|")[3].strip() for r in rows] == ["torch", "cuda", "cuda-fp16"]
    # fp32 runtime against torch: the same function; fp16: close
    fp32 = float(rows[1].split("|")[9].split("/")[0])
    fp16 = float(rows[2].split("|")[9].split("/")[0])
    assert fp32 < 1e-5 and 1e-6 < fp16 < FP16_TOLERANCE["median_tol"]
