"""The default model shipped inside the package (trained by this project; see
training/README.md): ``runtime/data/default.onnx`` and its record ``default.json``."""
from __future__ import annotations

from importlib import resources

from pvamvs.core.errors import InputError


def bundled_model_path() -> str:
    path = resources.files("pvamvs.runtime") / "data" / "default.onnx"
    if not path.is_file():
        raise InputError(str(path), "no bundled model in this installation (give --onnx MODEL)")
    return str(path)
