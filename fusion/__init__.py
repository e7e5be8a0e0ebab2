"""Torch-free depth-map aggregation, filtering and point-cloud fusion (NumPy + OpenCV).

Python API (what ``pva-infer`` calls after the network)::

    from pvamvs.fusion import (FusionOptions, MMPOptions, fuse_depth_maps, map_camera,
                               mmp_aggregate, write_ply)

    cams = {v: map_camera(image_cam[v], (img_w, img_h), depth[v].shape) for v in depth}
    # optional, with per-level maps (level 0 finest):
    depth, conf, mmp_stats = mmp_aggregate(cams, [(depth, conf), (depth1, conf1)], pairs, MMPOptions())
    points, colors, stats = fuse_depth_maps(cams, depth, conf, images_or_loader, pairs, FusionOptions())
    write_ply("cloud.ply", points, colors)

Modules, one job each: ``geometry`` (reprojection and the consistency check),
``filter_fuse`` (the filtering/fusion rule), ``mmp`` (pyramid aggregation),
``colors`` (point colours), ``resample`` / ``voxel`` (map and cloud resampling),
``depth_io`` (reading a DEPTHS folder). PLY I/O is :mod:`pvamvs.core.ply`,
``pva-fuse`` is :mod:`pvamvs.cli.fuse`. The straightforward implementation the
tests and bench compare with is ``tests/naive_fusion.py``, their analytic
scenes ``tests/fusion_scenes.py``.
"""
from pvamvs.core.ply import read_ply, write_ply
from pvamvs.fusion.filter_fuse import FusionOptions, ViewStats, fuse_depth_maps, map_camera
from pvamvs.fusion.mmp import MMPOptions, MMPViewStats, mmp_aggregate

__all__ = [
    "FusionOptions",
    "MMPOptions",
    "MMPViewStats",
    "ViewStats",
    "fuse_depth_maps",
    "map_camera",
    "mmp_aggregate",
    "read_ply",
    "write_ply",
]
