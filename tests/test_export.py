"""pva-export on small random models: a valid, self-describing, dynamic-size ONNX file."""

import numpy as np
import onnx
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from support import run_cmd

from pvamvs.core.onnx_contract import INPUTS, ModelInfo
from pvamvs.export.onnx_export import example_inputs
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import load_checkpoint, save_checkpoint


@pytest.fixture(scope="module")
def own_ckpt(tmp_path_factory):
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="vamvsnet-voxel", views=3, depths=(16, 8), cost_sign=-1, depth_sampling="inverse"))
    path = tmp_path_factory.mktemp("ckpt") / "voxel.ckpt"
    save_checkpoint(path, net, epoch=1)
    return path


def test_export_with_no_flags_uses_recorded_config_and_default_name(own_ckpt):
    proc = run_cmd("pva-export", str(own_ckpt))
    out = own_ckpt.with_suffix(".onnx")
    assert out.exists() and "verified against torch" in proc.stderr
    model = onnx.load(str(out))
    onnx.checker.check_model(model, full_check=True)
    meta = {p.key: p.value for p in model.metadata_props}
    info = ModelInfo.from_metadata(meta)
    assert (info.arch, info.views, info.depths, info.cost_sign, info.depth_sampling) == ("vamvsnet-voxel", 3, (16, 8), -1, "inverse")
    assert len(meta["pva.source_sha256"]) == 64
    ops = {(n.domain, n.op_type) for n in model.graph.node}
    assert all(domain in ("", "ai.onnx") for domain, _ in ops), ops  # no contrib ops
    assert not any(op in ("Inverse",) for _, op in ops)
    assert model.graph.initializer  # weights inside the file
    # Exporting again refuses to overwrite.
    again = run_cmd("pva-export", str(own_ckpt), check=False)
    assert again.returncode == 2 and "output exists" in again.stderr and again.stderr.count("\n") == 1


def test_exported_graph_is_dynamic_in_h_w_and_equals_torch(own_ckpt, tmp_path):
    out = tmp_path / "m.onnx"
    run_cmd("pva-export", str(own_ckpt), "-o", str(out))
    net, _, _ = load_checkpoint(own_ckpt)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    for (h, w), d in (((64, 96), 16), ((160, 64), 8)):
        feeds = example_inputs(3, d, h, w, seed=5)
        depth, conf = sess.run(["depth", "confidence"], feeds)  # format 2 also outputs the features
        with torch.no_grad():
            ref = net(*(torch.from_numpy(feeds[k]) for k in INPUTS))
        assert depth.shape == (1, h // 4, w // 4)
        rel = np.abs(depth - ref["depth"].numpy()) / ref["depth"].numpy()
        assert np.median(rel) < 1e-5 and rel.max() < 1e-3
        assert np.mean((conf > 0.5) == (ref["confidence"].numpy() > 0.5)) >= 0.999


def test_fixed_n_and_d_when_one_depth(tmp_path):
    torch.manual_seed(0)
    net = build_model(ModelConfig(arch="mvsnet", views=2, depths=(8,), cost_sign=1))
    ck = tmp_path / "mvs.ckpt"
    save_checkpoint(ck, net, epoch=0)
    run_cmd("pva-export", str(ck))
    g = onnx.load(str(tmp_path / "mvs.onnx")).graph
    dims = {i.name: [d.dim_value or d.dim_param for d in i.type.tensor_type.shape.dim] for i in g.input}
    assert dims["images"] == ["B", 2, 3, "H", "W"]
    assert dims["depth_values"] == ["B", 8]
    assert dims["src_rot"] == ["B", 1, 3, 3]


@pytest.mark.parametrize(
    "args,needle",
    [(["--depths", "12"], "multiples of 8"), (["--depths", "a,b"], "comma-separated integers"), (["--views", "1"], "at least 2")],
)
def test_bad_flags_fail_in_one_line(own_ckpt, tmp_path, args, needle):
    proc = run_cmd("pva-export", str(own_ckpt), "-o", str(tmp_path / "x.onnx"), *args, check=False)
    assert proc.returncode == 2 and needle in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert not (tmp_path / "x.onnx").exists()


def test_missing_checkpoint_names_the_file(tmp_path):
    proc = run_cmd("pva-export", str(tmp_path / "nope.ckpt"), check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"pva-export: error: {tmp_path / 'nope.ckpt'}: no such checkpoint file"
