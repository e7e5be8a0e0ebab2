"""The last step of pva-infer: pyramid aggregation (MMP) and fusion into OUT/fused.ply."""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from pvamvs.core.ply import write_ply
from pvamvs.fusion.filter_fuse import FusionOptions, fuse_depth_maps
from pvamvs.fusion.mmp import MMPOptions, mmp_aggregate
from pvamvs.pipeline.infer import SceneResult
from pvamvs.runtime.pyramid import base_image
from pvamvs.runtime.scene import Scene


@dataclass
class FuseReport:
    points: int
    path: str
    views: list[dict]
    mmp_replaced: int | None
    nonfinite_dropped: int
    xyz: np.ndarray  # [M, 3] float32
    rgb: np.ndarray  # [M, 3] uint8


def fuse_result(
    result: SceneResult,
    scene: Scene,
    out_path: str,
    fusion: FusionOptions,
    mmp: MMPOptions | None = None,
    max_size: int | None = None,
) -> FuseReport:
    """MMP over the levels in ``result`` (when there are several), then fusion
    over every listed source of each reference; writes the PLY atomically.
    MMP thresholds left None follow ``fusion.conf`` (:meth:`MMPOptions.for_threshold`),
    as every CLI sets them."""
    level0 = result.maps.get(0, {})
    cameras = {v: cam for v, (_, _, cam) in level0.items()}
    depths = {v: d for v, (d, _, _) in level0.items()}
    confs = {v: c for v, (_, c, _) in level0.items()}
    replaced = None
    if len(result.maps) > 1:
        levels = [
            ({v: d for v, (d, _, _) in result.maps[k].items()}, {v: c for v, (_, c, _) in result.maps[k].items()})
            for k in sorted(result.maps)
        ]
        depths, confs, stats = mmp_aggregate(cameras, levels, scene.pairs, (mmp or MMPOptions()).for_threshold(fusion.conf))
        replaced = int(sum(s.replaced for s in stats))

    def image(v: int) -> np.ndarray:
        return base_image(scene.views[v], max_size)[0]

    pairs = {v: scene.pairs[v] for v in depths}
    points, colors, stats = fuse_depth_maps(cameras, depths, confs, image, pairs, fusion)
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    write_ply(out_path, points, colors)
    return FuseReport(
        points=int(len(points)),
        path=out_path,
        views=[s.as_dict() for s in stats],
        mmp_replaced=replaced,
        nonfinite_dropped=int(sum(s.nonfinite_depth for s in stats)),
        xyz=points,
        rgb=colors,
    )
