"""The one library path: scene in, depth maps and the fused cloud out.

``pva-infer`` and ``pva-demo`` call :func:`reconstruct`; an application embedding
the runtime calls the same function, so the same inputs and defaults give the same
files and the same cloud.

>>> from pvamvs.runtime import DepthModel, load_scene
>>> from pvamvs.pipeline import ReconstructOptions, reconstruct
>>> model = DepthModel("model.onnx")                       # load once
>>> result = model.infer(images, cameras, depth_values)    # one reference view, arrays in and out
>>> scene = load_scene("scene/", bbox=(x0, y0, z0, x1, y1, z1))
>>> run = reconstruct(model, scene, "out/")                # every view, then OUT/fused.ply
>>> run.points.shape, run.maps[0][ref][0].shape            # (M, 3), depth of view ``ref``
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field

import numpy as np

from pvamvs.core.progress import Progress
from pvamvs.fusion.filter_fuse import FusionOptions
from pvamvs.pipeline.fuse import FuseReport, fuse_result
from pvamvs.pipeline.infer import SceneResult, check_memory, infer_scene, write_summary
from pvamvs.pipeline.options import ReconstructOptions
from pvamvs.pipeline.report import ReportResult, write_report
from pvamvs.pipeline.resume import locked_output
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene import Scene
from pvamvs.runtime.scene_loader import load_scene


@dataclass
class Reconstruction:
    """Depth maps per level and view (``maps[level][view] = (depth, confidence,
    camera)``) and, unless fusion was off, the fused cloud."""

    result: SceneResult
    fused: FuseReport | None = None
    fusion_options: FusionOptions | None = None
    summary: dict = field(default_factory=dict)
    seconds: float = 0.0
    report: ReportResult | None = None

    @property
    def maps(self):
        return self.result.maps

    @property
    def points(self) -> np.ndarray | None:
        return None if self.fused is None else self.fused.xyz

    @property
    def colors(self) -> np.ndarray | None:
        return None if self.fused is None else self.fused.rgb

    @property
    def fusion_stats(self) -> list:
        return [] if self.fused is None else self.fused.views


def reconstruct(
    model: DepthModel | str,
    scene: Scene | str,
    out_dir: str | os.PathLike,
    options: ReconstructOptions | None = None,
    progress: Progress | None = None,
) -> Reconstruction:
    """Every reference view at every level, ``OUT/fused.ply`` (unless
    ``options.fuse`` is off), ``OUT/summary.json`` and ``OUT/report.html`` (unless
    ``options.report`` is off); the arrays are returned."""
    t0 = time.perf_counter()
    options = options or ReconstructOptions()
    if isinstance(model, (str, os.PathLike)):
        model = DepthModel(model, threads=options.threads)
    if isinstance(scene, (str, os.PathLike)):
        scene = load_scene(scene)
    out_dir = os.fspath(out_dir)
    check_memory(model, scene, options.infer)  # before the folder is touched
    with locked_output(out_dir, options.infer.overwrite):  # through fusion and the summary
        rec = _reconstruct(model, scene, out_dir, options, progress)
    rec.seconds = time.perf_counter() - t0
    return rec


def _reconstruct(model: DepthModel, scene: Scene, out_dir: str, options: ReconstructOptions, progress: Progress | None) -> Reconstruction:
    result = infer_scene(model, scene, out_dir, options.infer, progress)
    rec = Reconstruction(result)
    extra = {}
    if options.fuse:
        fusion, mmp = options.resolved(model)
        t1 = time.perf_counter()
        rec.fused = fuse_result(result, scene, os.path.join(out_dir, "fused.ply"), fusion, mmp, options.infer.max_size)
        rec.fusion_options = fusion
        extra["fusion"] = fusion_summary(rec.fused, fusion, time.perf_counter() - t1)
    rec.summary = write_summary(os.path.join(out_dir, "summary.json"), model, scene, result, extra)
    if options.report:
        rec.report = write_report(out_dir)
    return rec


def fusion_summary(fused: FuseReport, fusion: FusionOptions, seconds: float) -> dict:
    """summary.json's ``fusion`` entry."""
    return {
        "points": fused.points, "path": fused.path, "seconds": seconds,
        "mmp_replaced_pixels": fused.mmp_replaced, "nonfinite_depths_dropped": fused.nonfinite_dropped,
        "options": dataclasses.asdict(fusion), "views": fused.views,
    }
