"""MVSNet's view-selection score, computed from ground-truth depth instead of SfM points.

MVSNet scores a pair of views by ``sum_p G(theta_ij(p))`` over the sparse
points p seen by both, with ``theta`` the angle between the two viewing rays
at p and a piecewise Gaussian ``G`` (:mod:`pvamvs.core.view_score`). Here the points are a
regular sample of each view's depth map; a point counts for view j when it
projects inside j's image and agrees (within ``rel_tol``) with j's depth
there, i.e. when j actually sees it.
"""
from __future__ import annotations

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.core.view_score import mvsnet_angle_score


def sample_points(cam: Camera, depth: np.ndarray, step: int) -> np.ndarray:
    """World points [M,3] of every ``step``-th pixel with depth > 0."""
    ys, xs = np.mgrid[0 : depth.shape[0] : step, 0 : depth.shape[1] : step]
    d = depth[ys, xs].astype(np.float64).ravel()
    keep = d > 0
    return cam.unproject(np.stack([xs.ravel()[keep], ys.ravel()[keep]], axis=1), d[keep])


def visible_in(cam: Camera, depth: np.ndarray, points: np.ndarray, rel_tol: float = 0.01) -> np.ndarray:
    """bool [M]: the points lie in ``cam``'s image and are not occluded there."""
    uv, z = cam.project(points)
    front = z > 1e-9
    u, v = np.rint(uv[:, 0]), np.rint(uv[:, 1])
    h, w = depth.shape
    inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    vis = np.zeros(points.shape[0], bool)
    ui, vi = u[inside].astype(np.int64), v[inside].astype(np.int64)
    dz = depth[vi, ui]
    vis[np.nonzero(inside)[0]] = (dz > 0) & (np.abs(dz - z[inside]) <= rel_tol * z[inside])
    return vis


def view_scores(cameras: list[Camera], depths: list[np.ndarray], step: int = 8) -> np.ndarray:
    """Symmetric [V,V] scores (0 on the diagonal)."""
    n = len(cameras)
    scores = np.zeros((n, n))
    centers = [c.center for c in cameras]
    for i in range(n):
        pts = sample_points(cameras[i], depths[i], step)
        if pts.shape[0] == 0:
            continue
        ri = centers[i] - pts
        ri /= np.linalg.norm(ri, axis=1, keepdims=True)
        for j in range(n):
            if j == i:
                continue
            vis = visible_in(cameras[j], depths[j], pts)
            if not vis.any():
                continue
            rj = centers[j] - pts[vis]
            rj /= np.linalg.norm(rj, axis=1, keepdims=True)
            cos = np.clip(np.einsum("ij,ij->i", ri[vis], rj), -1.0, 1.0)
            scores[i, j] += mvsnet_angle_score(np.degrees(np.arccos(cos))).sum()
    return scores + scores.T


def pair_lists(scores: np.ndarray, max_sources: int = 10) -> dict[int, list[tuple[int, float]]]:
    """Per view, up to ``max_sources`` (view, score) with score > 0, best first."""
    out = {}
    for i in range(scores.shape[0]):
        order = [j for j in np.argsort(-scores[i], kind="stable") if j != i and scores[i, j] > 0]
        out[i] = [(int(j), float(scores[i, j])) for j in order[:max_sources]]
    return out
