"""training/interpolate_weights.py: the line between two checkpoints of one model."""
from __future__ import annotations

import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from support import training_tool

from pvamvs.core.digest import file_sha256
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import read_checkpoint, save_checkpoint


def _checkpoint(path, seed: int, **config) -> dict:
    torch.manual_seed(seed)
    net = build_model(ModelConfig(**{"arch": "vamvsnet", "views": 3, "depths": (16,), "cost_sign": -1, **config}))
    save_checkpoint(path, net, epoch=0)
    return read_checkpoint(path)["model"]


def test_weights_are_the_straight_line_between_the_two(tmp_path, capsys):
    base = _checkpoint(tmp_path / "a.ckpt", 0)
    tuned = _checkpoint(tmp_path / "b.ckpt", 1, views=5, depths=(32,))  # N and D shape no weight
    tool = training_tool("interpolate_weights")
    for alpha in (0.0, 0.25, 1.0):
        out = tmp_path / f"m{alpha}.ckpt"
        assert tool.main([str(tmp_path / "a.ckpt"), str(tmp_path / "b.ckpt"), "--alpha", str(alpha), "-o", str(out)]) == 0
        ckpt = read_checkpoint(out)
        floats = [k for k, v in base.items() if v.is_floating_point()]
        assert floats and any(not torch.equal(base[k], tuned[k]) for k in floats)
        for k in floats:
            torch.testing.assert_close(ckpt["model"][k], (1 - alpha) * base[k] + alpha * tuned[k], rtol=1e-6, atol=1e-7)
        assert ckpt["config"]["views"] == 3 and ckpt["config"]["depths"] == [16]  # BASE's config
        assert ckpt["interpolated"]["alpha"] == alpha and ckpt["interpolated"]["tuned_sha256"] == file_sha256(tmp_path / "b.ckpt")
    capsys.readouterr()


def test_bad_input_is_one_line_and_nothing_is_written(tmp_path, capsys):
    _checkpoint(tmp_path / "a.ckpt", 0)
    _checkpoint(tmp_path / "g.ckpt", 1, gate_norm="gn")
    (tmp_path / "out.ckpt").write_bytes(b"mine")
    tool = training_tool("interpolate_weights")
    cases = [
        (["a.ckpt", "g.ckpt", "--alpha", "0.5", "-o", "new.ckpt"], "gate_norm differ from"),
        (["a.ckpt", "a.ckpt", "--alpha", "1.5", "-o", "new.ckpt"], "outside [0, 1]"),
        (["a.ckpt", "missing.ckpt", "--alpha", "0.5", "-o", "new.ckpt"], "no such checkpoint file"),
        (["a.ckpt", "a.ckpt", "--alpha", "0.5", "-o", "out.ckpt"], "exists (give --overwrite"),
    ]
    for argv, message in cases:
        assert tool.main([str(tmp_path / a) if a.endswith(".ckpt") else a for a in argv]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1
    assert not (tmp_path / "new.ckpt").exists() and (tmp_path / "out.ckpt").read_bytes() == b"mine"
