"""Seeded, area-uniform sampling of a triangle mesh, so a mesh GT can be compared as points."""
from __future__ import annotations

import numpy as np


def triangle_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``count`` points drawn uniformly over the surface area of the mesh (float64 [count,3]).

    A face is picked with probability proportional to its area, then a point uniformly
    inside it (the square-to-triangle fold keeps the density flat). The same ``seed`` gives
    the same points, so repeated evaluations of one mesh agree.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if count <= 0:
        raise ValueError(f"sample count must be positive, got {count}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise ValueError(f"faces must be a non-empty [F,3] array, got shape {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError("faces index vertices that do not exist")
    areas = triangle_areas(vertices, faces)
    total = areas.sum()
    if not (np.isfinite(total) and total > 0):
        raise ValueError("the mesh has no surface area to sample (all faces degenerate)")
    rng = np.random.default_rng(seed)
    # Cumulative areas + searchsorted is rng.choice(p=...) without its normalisation check,
    # which rejects probability vectors that are off by rounding on meshes with many faces.
    cumulative = np.cumsum(areas)
    picked = np.searchsorted(cumulative, rng.random(count) * cumulative[-1], side="right")
    picked = np.minimum(picked, len(faces) - 1)
    u, v = rng.random((2, count))
    fold = u + v > 1.0
    u[fold], v[fold] = 1.0 - u[fold], 1.0 - v[fold]
    tri = vertices[faces[picked]]
    return tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
