"""How far apart a scene's depth planes lie in its source images, in feature pixels.

A model's confidence is the probability mass of the 4 planes around its estimate,
so what a confidence means depends on how many pixels those planes span: the same
D over the same depth range spans 4x more pixels in a 4x larger image.
``training/plane_spacing.py`` prints these spacings; ``training/calibrate_conf.py``
prints them beside each threshold it calibrates.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.hypotheses import depth_hypotheses
from pvamvs.core.onnx_contract import FEATURE_STRIDE
from pvamvs.runtime.view_selection import sized_camera


def plane_steps(ref: Camera, sources: Sequence[Camera], depth_values: np.ndarray, grid: int = 5) -> np.ndarray:
    """Source-pixel steps between consecutive planes at the network's 1/4 scale.

    A ``grid`` x ``grid`` lattice of ``ref``'s pixels (10%-90% of its ``size``) is
    cast to every depth in ``depth_values`` and projected into each source;
    returns the steps of the points in front of both planes' sources, pooled.
    """
    if ref.size is None:
        raise ValueError("the reference camera's image size is not known")
    w, h = ref.size
    u, v = np.meshgrid(np.linspace(0.1, 0.9, grid) * w, np.linspace(0.1, 0.9, grid) * h)
    pixels = np.stack([u.ravel(), v.ravel()], axis=1)
    z = np.asarray(depth_values, dtype=np.float64)
    # Every lattice pixel at every plane, plane-major: [D * P, 3].
    world = ref.unproject(np.tile(pixels, (len(z), 1)), np.repeat(z, len(pixels)))
    steps = []
    for src in sources:
        uv, depth = src.project(world)
        uv, front = uv.reshape(len(z), len(pixels), 2), (depth > 0).reshape(len(z), len(pixels))
        step = np.linalg.norm(np.diff(uv, axis=0), axis=2) / FEATURE_STRIDE
        steps.append(step[front[1:] & front[:-1]])
    return np.concatenate(steps) if steps else np.zeros(0)


def scene_plane_steps(scene, depths: int, sampling: str, views: int, interval_scale: float = 1.0) -> np.ndarray:
    """:func:`plane_steps` of every reference of ``scene`` with its first ``views`` - 1
    pair sources, D planes sampled as pva-infer samples them, pooled."""
    steps = []
    for ref in scene.reference_ids():
        cam = sized_camera(scene.views[ref])
        z = depth_hypotheses(cam, depths, sampling, interval_scale)
        steps.append(plane_steps(cam, [sized_camera(scene.views[s]) for s in scene.pairs.get(ref, [])[: views - 1]], z))
    return np.concatenate(steps) if steps else np.zeros(0)
