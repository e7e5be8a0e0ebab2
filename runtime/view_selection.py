"""Source-view selection with MVSNet's score when the scene has no pair.txt.

score(i, j) = sum over 3D points seen by both of G(theta), theta the angle
between the two viewing rays at the point, G a piecewise Gaussian centred on
theta0 = 5 deg with sigma 1 below and 10 above (Yao et al., MVSNet, 2018).
Points are the sparse model's (with COLMAP's visibility) or, without a sparse
model, pseudo-points: a grid of each view's pixels back-projected to the middle
of its depth range, counted as seen by a view when they project inside it in front of it.
"""
from __future__ import annotations

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.images import image_size
from pvamvs.core.view_score import mvsnet_angle_score
from pvamvs.runtime.scene import Scene, View


def sized_camera(view: View) -> Camera:
    """The view's camera, with its image size read from the file's header where
    the scene did not give one."""
    return view.camera if view.camera.size is not None else view.camera.with_size(image_size(view.image_path))


def _pseudo_points(scene: Scene, grid: int = 12) -> np.ndarray:
    pts = []
    for view in scene.views.values():
        cam = sized_camera(view)
        if cam.depth_min is None:
            continue
        dmax = cam.depth_max if cam.depth_max is not None else cam.depth_min + (cam.depth_num or 192) * (cam.depth_interval or 0)
        d = 0.5 * (cam.depth_min + dmax)
        w, h = cam.size
        u, v = np.meshgrid(np.linspace(0.05, 0.95, grid) * w, np.linspace(0.05, 0.95, grid) * h)
        pts.append(cam.unproject(np.stack([u.ravel(), v.ravel()], axis=1), np.full(u.size, d)))
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _visibility(scene: Scene, points: np.ndarray, ids: list[int]) -> np.ndarray:
    """[V, M] bool: point m in front of view v and inside its image."""
    vis = np.zeros((len(ids), len(points)), bool)
    for a, vid in enumerate(ids):
        cam = sized_camera(scene.views[vid])
        uv, z = cam.project(points)
        vis[a] = (z > 0) & cam.inside(uv)
    return vis


def select_views(scene: Scene, num_sources: int = 10) -> dict[int, list[tuple[int, float]]]:
    """Per view, up to ``num_sources`` (source id, score) pairs with score > 0, best first."""
    ids = sorted(scene.views)
    centers = np.stack([scene.views[v].camera.center for v in ids])
    if scene.points is not None and len(scene.points) and all(scene.views[v].point_ids is not None for v in ids):
        points = scene.points
        vis = np.zeros((len(ids), len(points)), bool)
        for a, vid in enumerate(ids):
            vis[a, scene.views[vid].point_ids] = True
    else:
        points = _pseudo_points(scene)
        vis = _visibility(scene, points, ids)
    pairs = {}
    for a, vid in enumerate(ids):
        scores = np.zeros(len(ids))
        for b in range(len(ids)):
            if a == b:
                continue
            common = vis[a] & vis[b]
            if not common.any():
                continue
            p = points[common]
            ra = centers[a] - p
            rb = centers[b] - p
            cos = np.sum(ra * rb, 1) / (np.linalg.norm(ra, axis=1) * np.linalg.norm(rb, axis=1) + 1e-12)
            theta = np.degrees(np.arccos(np.clip(cos, -1, 1)))
            scores[b] = mvsnet_angle_score(theta).sum()
        order = [b for b in np.argsort(-scores, kind="stable") if scores[b] > 0][:num_sources]
        pairs[vid] = [(ids[b], float(scores[b])) for b in order]
    return pairs
