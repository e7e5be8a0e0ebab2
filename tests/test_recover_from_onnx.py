"""training/recover_from_onnx.py: weights read back from an exported model, and
pva-train's --bn-eval that fine-tuning such weights needs."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
pytest.importorskip("onnxruntime")

from support import training_tool

from pvamvs.export.onnx_export import export_onnx
from pvamvs.models.config import ModelConfig
from pvamvs.models.network import DepthNet
from pvamvs.models.train import set_training


def _tool():
    return training_tool("recover_from_onnx")


def _random_model(seed: int) -> DepthNet:
    torch.manual_seed(seed)
    net = DepthNet(ModelConfig(arch="vamvsnet", views=3, depths=(16,), depth_sampling="inverse"))
    with torch.no_grad():
        for name, p in net.named_parameters():
            p.copy_(torch.randn_like(p) * (0.3 if "conv" in name else 0.1) + (1.0 if name.endswith("gn.weight") else 0.0))
        for m in net.modules():  # a gate BatchNorm with real statistics, folded away by the export
            if isinstance(m, torch.nn.BatchNorm3d):
                m.running_mean.fill_(0.3)
                m.running_var.fill_(2.0)
                m.weight.fill_(1.7)
                m.bias.fill_(-0.2)
    return net.eval()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("rec") / "m.onnx")
    net = _random_model(3)
    export_onnx(net, path, 3, (16,), fusion_conf=0.6)
    return net, path


def test_recovered_checkpoint_holds_the_exported_weights_and_reproduces_the_file(exported, tmp_path):
    from pvamvs.models.checkpoint import load_checkpoint

    tool = _tool()
    net, path = exported
    out = str(tmp_path / "r.ckpt")
    assert tool.main([path, "-o", out]) == 0
    rec, cfg, ckpt = load_checkpoint(out)
    assert (cfg.arch, cfg.views, cfg.depths) == ("vamvsnet", 3, (16,)) and ckpt["fusion_conf"] == pytest.approx(0.6)
    orig, got = net.state_dict_for_checkpoint(), rec.state_dict_for_checkpoint()
    for k, v in orig.items():
        if not k.startswith("volumegate."):  # every parameter outside the gate comes back bit for bit
            assert torch.equal(v, got[k]), k
    # the gate is the same function in eval mode (its BatchNorm folded into the convs)
    s = torch.rand(1, 32, 4, 5, 6)
    with torch.no_grad():
        np.testing.assert_allclose(rec.volumegate(s).numpy(), net.volumegate(s).numpy(), rtol=1e-5, atol=1e-6)
    again = str(tmp_path / "again.onnx")
    export_onnx(rec, again, 3, (16,), fusion_conf=0.6)
    worst = tool.compare_files(path, again, 3, 16)
    assert worst["depth_max_rel"] < 1e-5 and worst["confidence_max_abs"] < 1e-4
    assert tool.main([path, "-o", out]) == 2  # not overwritten unasked


def test_a_file_without_the_newer_exporters_constants_is_still_read(tmp_path, monkeypatch):
    """Files exported before the sum over sources became a MatMul with a row of
    ones have no such constants; the weights still come back exactly."""
    import pvamvs.models.aggregation as aggregation
    from pvamvs.models.checkpoint import load_checkpoint

    tool = _tool()
    net = _random_model(5)
    older = str(tmp_path / "older.onnx")
    with monkeypatch.context() as m:
        m.setattr(aggregation, "sum_leading", lambda x: x.sum(0))
        export_onnx(net, older, 3, (16,))
    import onnx

    def matmuls(graph):
        return sum(n.op_type == "MatMul" for n in graph.node) + sum(
            matmuls(a.g) for n in graph.node for a in n.attribute if a.type == onnx.AttributeProto.GRAPH)

    newer = str(tmp_path / "newer.onnx")
    export_onnx(net, newer, 3, (16,))
    assert matmuls(onnx.load(older).graph) < matmuls(onnx.load(newer).graph)  # really an older graph
    out = str(tmp_path / "r.ckpt")
    assert tool.main([older, "-o", out]) == 0
    got = load_checkpoint(out)[0].state_dict_for_checkpoint()
    for k, v in net.state_dict_for_checkpoint().items():
        if not k.startswith("volumegate."):
            assert torch.equal(v, got[k]), k


def test_bad_input_is_one_line_and_writes_nothing(tmp_path, capsys):
    tool = _tool()
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    assert tool.main([str(bad), "-o", str(tmp_path / "x.ckpt")]) == 2
    assert tool.main([str(tmp_path / "missing.onnx"), "-o", str(tmp_path / "y.ckpt")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("recover_from_onnx.py: error: ") for line in err)
    assert "bad.onnx" in err[0] and "missing.onnx" in err[1]
    assert not list(tmp_path.glob("*.ckpt"))


def test_bn_eval_keeps_batchnorm_statistics_while_training():
    net = _random_model(4)
    set_training(net, bn_eval=True)
    bns = [m for m in net.modules() if isinstance(m, torch.nn.BatchNorm3d)]
    assert net.training and bns and not any(m.training for m in bns)
    before = [m.running_mean.clone() for m in bns]
    views = torch.rand(1, 3, 3, 64, 64)
    rot = torch.eye(3).expand(1, 2, 3, 3).contiguous()
    trans = torch.tensor([[[0.05, 0.0, 0.0], [-0.05, 0.0, 0.0]]])
    out = net(views, rot, trans, torch.linspace(1.0, 2.0, 16)[None])
    out["depth"].mean().backward()
    assert all(torch.equal(a, m.running_mean) for a, m in zip(before, bns))
    set_training(net, bn_eval=False)
    assert all(m.training for m in bns)
