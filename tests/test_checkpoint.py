"""Checkpoint import: every accepted form, arch detection, and clean refusals."""
import os

import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")

from pvamvs.core.errors import InputError
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import load_checkpoint, save_checkpoint


def released_state(arch="vamvsnet", seed=0):
    torch.manual_seed(seed)
    net = build_model(ModelConfig(arch=arch, cost_sign=1 if arch == "mvsnet" else -1))
    return net, {"module." + k: v for k, v in net.state_dict_for_checkpoint().items()}


@pytest.mark.parametrize("arch,sign", [("vamvsnet", -1), ("mvsnet", 1)])
def test_public_form_with_module_prefix_detects_arch_and_sign(tmp_path, arch, sign):
    net, state = released_state(arch)
    path = tmp_path / "model_000003.ckpt"
    torch.save({"epoch": 3, "model": state, "optimizer": {}}, path)
    loaded, cfg, ckpt = load_checkpoint(path)
    assert cfg.arch == arch and cfg.cost_sign == sign and ckpt["epoch"] == 3
    for k, v in net.state_dict_for_checkpoint().items():
        assert torch.equal(loaded.state_dict_for_checkpoint()[k], v)


def test_bare_state_dict_and_overrides(tmp_path):
    _, state = released_state("vamvsnet")
    path = tmp_path / "bare.pth"
    torch.save({k[len("module."):]: v for k, v in state.items()}, path)
    _, cfg, _ = load_checkpoint(path, cost_sign=1)
    assert cfg.arch == "vamvsnet" and cfg.cost_sign == 1


@pytest.mark.parametrize("arch", ["vamvsnet-pixel", "vamvsnet-voxel", "mvsnet"])
def test_own_form_round_trips_config(tmp_path, arch):
    torch.manual_seed(1)
    net = build_model(ModelConfig(arch=arch, views=3, depths=(32, 16), cost_sign=-1, depth_sampling="inverse"))
    path = tmp_path / "own.ckpt"
    save_checkpoint(path, net, epoch=7)
    assert not [p for p in os.listdir(tmp_path) if p != "own.ckpt"]  # no temporary left behind
    loaded, cfg, ckpt = load_checkpoint(path)
    assert cfg == net.config and ckpt["epoch"] == 7
    x = torch.rand(1, 3, 3, 32, 32)
    args = (x, torch.eye(3).expand(1, 2, 3, 3), torch.zeros(1, 2, 3), torch.linspace(1, 2, 16)[None])
    with torch.no_grad():
        assert torch.equal(net.eval()(*args)["depth"], loaded(*args)["depth"])


def test_wrong_keys_are_listed_in_one_line(tmp_path):
    _, state = released_state("vamvsnet")
    state.pop("module.volumegate.1.0.bias")
    state["module.refine.conv.weight"] = torch.zeros(1)
    path = tmp_path / "bad.ckpt"
    torch.save({"model": state}, path)
    with pytest.raises(InputError) as e:
        load_checkpoint(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    assert "missing keys volumegate.1.0.bias" in msg and "unknown keys refine.conv.weight" in msg


def test_wrong_shapes_are_reported(tmp_path):
    _, state = released_state("mvsnet")
    state["module.feature.feature.bias"] = torch.zeros(7)
    path = tmp_path / "shape.ckpt"
    torch.save({"model": state}, path)
    with pytest.raises(InputError, match=r"wrong shapes.*feature.feature.bias \(7,\)"):
        load_checkpoint(path)


def test_not_a_dict_and_not_a_checkpoint(tmp_path):
    p = tmp_path / "list.ckpt"
    torch.save([1, 2, 3], p)
    with pytest.raises(InputError, match="is a list, expected a dict"):
        load_checkpoint(p)
    q = tmp_path / "text.ckpt"
    q.write_text("hello")
    with pytest.raises(InputError, match="not a readable PyTorch checkpoint"):
        load_checkpoint(q)


class _Payload:
    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (open, (self.target, "w"))


def test_pickle_that_would_run_code_is_refused_and_does_not_run(tmp_path):
    target = tmp_path / "pwned.txt"
    path = tmp_path / "evil.ckpt"
    torch.save({"model": _Payload(str(target))}, path, pickle_protocol=2)
    assert not target.exists()
    with pytest.raises(InputError, match="refused"):
        load_checkpoint(path)
    assert not target.exists()
    # The same file loaded unsafely really would create it: the test can fail.
    with open(path, "rb"):
        pass
    torch.load(path, weights_only=False)
    assert target.exists()
