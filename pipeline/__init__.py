"""Scene in, depth maps and a fused cloud out: the one library path every command calls.

>>> from pvamvs.runtime import DepthModel, load_scene
>>> from pvamvs.pipeline import ReconstructOptions, reconstruct
>>> run = reconstruct(DepthModel(path), load_scene("scene/"), "out/")
>>> run.points.shape, run.maps[0][ref][0].shape            # (M, 3), depth of view ``ref``
"""
from importlib import import_module

_EXPORTS = {
    "InferOptions": "options", "SceneResult": "infer", "infer_scene": "infer",
    "Reconstruction": "reconstruction", "ReconstructOptions": "options", "reconstruct": "reconstruction",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
