"""Analytic scenes with exact depth maps, for the fusion tests and the fusion bench.

A sphere (centre at the origin, radius 100) in front of a plane ``z = -120``, seen by
cameras on a grid of directions (+-``spread_deg``) at distance 600 looking at the origin, with
DTU-like intrinsics (focal 1.81 x map width). Depth maps are ray-traced in closed
form, so every view is consistent with every other up to the noise added.

``make_scene(n_views, width, height, n_sources, spread_deg) -> SyntheticScene``
    ``.cameras`` (map cameras), ``.depths`` (exact, float32), ``.pairs`` (the
    ``n_sources`` views with the closest viewing direction, best first).
``SyntheticScene.render(camera, shape) -> float32 [h,w]`` exact depth for any camera.
``SyntheticScene.distance(points) -> float64 [N]`` distance to the surface.
``perturb(depth, rel_sigma, outlier_fraction, rng) -> float32`` noisy copy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pvamvs.core.camera import Camera

SPHERE_RADIUS = 100.0
PLANE_Z = -120.0
CAMERA_DISTANCE = 600.0
FOCAL_PER_WIDTH = 723.0 / 400.0  # DTU at 1/4 size: f ~ 723 px for 400 px maps


def look_at(center: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World->camera 4x4 for a camera at ``center`` looking at ``target`` (y down)."""
    z = target - center
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    E = np.eye(4)
    E[:3, :3] = np.stack([x, y, z])
    E[:3, 3] = -E[:3, :3] @ center
    return E


@dataclass
class SyntheticScene:
    cameras: dict[int, Camera]
    depths: dict[int, np.ndarray]
    pairs: dict[int, list[int]]

    @staticmethod
    def render(camera: Camera, shape: tuple[int, int]) -> np.ndarray:
        h, w = shape
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        pix = np.stack([xs.ravel(), ys.ravel(), np.ones(h * w)])
        # World direction of each pixel's ray, scaled so that depth = distance along it.
        rays = camera.R.T @ (np.linalg.inv(camera.K) @ pix)
        c = camera.center
        a = np.sum(rays * rays, axis=0)
        b = 2.0 * (c @ rays)
        cc = c @ c - SPHERE_RADIUS**2
        disc = b * b - 4 * a * cc
        t_sphere = np.full(h * w, np.inf)
        hit = disc >= 0
        t_sphere[hit] = (-b[hit] - np.sqrt(disc[hit])) / (2 * a[hit])
        t_sphere[t_sphere <= 0] = np.inf
        with np.errstate(divide="ignore", invalid="ignore"):
            t_plane = (PLANE_Z - c[2]) / rays[2]
        t_plane[~(t_plane > 0)] = np.inf
        t = np.minimum(t_sphere, t_plane)
        t[~np.isfinite(t)] = 0.0
        return t.reshape(h, w).astype(np.float32)

    @staticmethod
    def distance(points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        d_sphere = np.abs(np.linalg.norm(p, axis=1) - SPHERE_RADIUS)
        d_plane = np.abs(p[:, 2] - PLANE_Z)
        return np.minimum(d_sphere, d_plane)


def make_cameras(n_views: int, width: int, height: int, spread_deg: float = 25.0) -> dict[int, Camera]:
    side = int(np.ceil(np.sqrt(n_views)))
    angles = np.radians(np.linspace(-spread_deg, spread_deg, side))
    f = FOCAL_PER_WIDTH * width
    K = np.array([[f, 0, width / 2.0], [0, f, height / 2.0], [0, 0, 1]])
    cams = {}
    for i in range(n_views):
        ax, ay = angles[i % side], angles[i // side]
        d = np.array([np.tan(ax), np.tan(ay), 1.0])
        center = CAMERA_DISTANCE * d / np.linalg.norm(d)
        cams[i] = Camera(K.copy(), look_at(center, np.zeros(3), np.array([0.0, 1.0, 0.0])))
    return cams


def rank_sources(cameras: dict[int, Camera], n_sources: int) -> dict[int, list[int]]:
    axes = {v: c.R[2] for v, c in cameras.items()}
    pairs = {}
    for v in cameras:
        others = [s for s in cameras if s != v]
        others.sort(key=lambda s: -float(axes[v] @ axes[s]))
        pairs[v] = others[:n_sources]
    return pairs


def make_scene(
    n_views: int = 9, width: int = 80, height: int = 60, n_sources: int = 4, spread_deg: float = 25.0
) -> SyntheticScene:
    cams = make_cameras(n_views, width, height, spread_deg)
    depths = {v: SyntheticScene.render(c, (height, width)) for v, c in cams.items()}
    return SyntheticScene(cams, depths, rank_sources(cams, n_sources))


def perturb(depth: np.ndarray, rel_sigma: float, outlier_fraction: float, rng: np.random.Generator) -> np.ndarray:
    d = depth.astype(np.float64) * (1.0 + rel_sigma * rng.standard_normal(depth.shape))
    out = rng.random(depth.shape) < outlier_fraction
    d[out] = rng.uniform(0.5, 1.5, out.sum()) * float(np.median(depth[depth > 0]))
    return d.astype(np.float32)
