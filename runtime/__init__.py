"""Torch-free scenes and inference: scene folders in, ONNX Runtime, depth and confidence maps out.

Names are imported on first use, so that importing one module (a scene reader,
say) does not load onnxruntime.
"""
from importlib import import_module

_EXPORTS = {
    "DepthModel": "onnx_model", "DepthResult": "onnx_model", "Scene": "scene", "View": "scene",
    "bundled_model_path": "bundled", "load_scene": "scene_loader",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
