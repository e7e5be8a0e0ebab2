"""Torch-free inference: scenes in, ONNX Runtime, depth and confidence maps out.

See :mod:`pvamvs.runtime.api` for the embedding API. Names are imported on first
use so that ``import pvamvs.runtime.errors`` (used everywhere) stays light.
"""
from importlib import import_module

_EXPORTS = {
    "Camera": "camera", "DepthModel": "onnx_model", "DepthResult": "onnx_model", "InferOptions": "pipeline",
    "InputError": "errors", "Reconstruction": "api", "Scene": "scene", "View": "scene",
    "infer_scene": "pipeline", "load_scene": "scene_loader", "reconstruct": "api",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
