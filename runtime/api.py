"""Python API for embedding (no torch). The CLI is built on these calls.

>>> from pvamvs.runtime import DepthModel, load_scene, reconstruct
>>> model = DepthModel("model.onnx")                       # load once
>>> result = model.infer(images, cameras, depth_values)    # one reference view, arrays in and out
>>> scene = load_scene("scene/", bbox=(x0, y0, z0, x1, y1, z1))
>>> run = reconstruct(model, scene, "out/")                # every view, then the fused cloud
>>> run.points.shape, run.maps[0][ref][0].shape            # (M, 3), depth of view ``ref``
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .onnx_model import DepthModel
from .pipeline import InferOptions, SceneResult, infer_scene
from .scene import Scene
from .scene_loader import load_scene


@dataclass
class Reconstruction:
    """Depth maps per level and view (``maps[level][view] = (depth, confidence,
    camera)``) and, unless fusion was off, the fused cloud."""

    result: SceneResult
    points: np.ndarray | None = None
    colors: np.ndarray | None = None
    fusion_stats: list = field(default_factory=list)

    @property
    def maps(self):
        return self.result.maps


def reconstruct(
    model: DepthModel | str,
    scene: Scene | str,
    out_dir: str | os.PathLike,
    options: InferOptions | None = None,
    fuse: bool = True,
    fusion_options=None,
    mmp_options=None,
) -> Reconstruction:
    """Scene in, depth maps and (``fuse``) ``OUT/fused.ply`` out; arrays returned."""
    if isinstance(model, (str, os.PathLike)):
        model = DepthModel(model)
    if isinstance(scene, (str, os.PathLike)):
        scene = load_scene(scene)
    options = options or InferOptions()
    result = infer_scene(model, scene, out_dir, options)
    rec = Reconstruction(result)
    if fuse:
        from pvamvs.fusion.filter_fuse import FusionOptions

        from .fuse_step import fuse_result

        path = os.path.join(os.fspath(out_dir), "fused.ply")
        report = fuse_result(result, scene, path, fusion_options or FusionOptions(), mmp_options, options.max_size)
        rec.points, rec.colors, rec.fusion_stats = report.xyz, report.rgb, report.views
    return rec
