"""training/bundle.py: the bundled model is replaced only by one that passes the re-bundling rule."""
from __future__ import annotations

import json
import shutil

import pytest

torch = pytest.importorskip("torch", reason="needs torch: pip install torch==2.13.0 and the export extra")
from support import training_tool

from pvamvs.core.digest import file_sha256
from pvamvs.core.errors import InputError
from pvamvs.models import ModelConfig, build_model
from pvamvs.models.checkpoint import save_checkpoint
from pvamvs.runtime.bundled import bundled_model_path


def test_an_untrained_model_is_refused_and_replaces_it_only_when_forced(tmp_path, capsys):
    try:
        model = bundled_model_path()
    except InputError as e:
        pytest.skip(f"no bundled model: {e}")
    data = tmp_path / "data"
    data.mkdir()
    shutil.copy(model, data / "default.onnx")
    shutil.copy(model.replace(".onnx", ".json"), data / "default.json")
    before = {p.name: file_sha256(str(p)) for p in data.iterdir()}
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "m.ckpt", build_model(ModelConfig(arch="vamvsnet", views=3, depths=(16,), cost_sign=-1)), epoch=0)
    args = [str(tmp_path / "m.ckpt"), "--seeds", "100100", "--holdout-seeds", "", "--data-dir", str(data)]

    assert training_tool("bundle").main(args) == 1
    assert "does not pass the re-bundling rule (F lower by more than 0.01 on: 100100" in capsys.readouterr().err
    assert {p.name: file_sha256(str(p)) for p in data.iterdir()} == before  # nothing written, no staging folder left

    assert training_tool("bundle").main([*args, "--force"]) == 0
    record = json.loads((data / "default.json").read_text())
    assert list(record["demo_seeds"]) == ["100100"] and record["exported"]["depths"] == [16]
    assert file_sha256(str(data / "default.onnx")) != before["default.onnx"]
    assert sorted(p.name for p in data.iterdir()) == ["default.json", "default.onnx"]
