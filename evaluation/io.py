"""Reading evaluation inputs: point clouds / meshes (trimesh or .npy) and depth maps (PFM or .npy).

Every problem with a file is an :class:`InputError` naming it, so ``pva-eval`` can print
one line instead of a traceback.
"""
from __future__ import annotations

import os

import numpy as np

from pvamvs.core.errors import InputError
from pvamvs.core.pfm import read_pfm
from pvamvs.evaluation.mesh import sample_surface

DEFAULT_MESH_SAMPLES = 1_000_000


def _check_points(path: str, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(path, f"expected [N,3] points, got an array of shape {points.shape}")
    if len(points) == 0:
        raise InputError(path, "the point cloud is empty")
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise InputError(path, f"{int(bad.sum())} of {len(points)} points are not finite")
    return np.ascontiguousarray(points)


def _load_npy(path: str) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except (OSError, ValueError) as e:
        raise InputError(path, f"cannot read .npy array ({e})") from None


def load_points(path: str | os.PathLike, *, mesh_samples: int = DEFAULT_MESH_SAMPLES, seed: int = 0) -> np.ndarray:
    """Points of a cloud file as float64 [N,3].

    A file with triangles (PLY, OBJ, STL, OFF, GLB ...) is a surface: ``mesh_samples``
    points are drawn uniformly over its area with ``seed``. A file without triangles gives
    its vertices. ``.npy`` must hold an [N,3] array.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputError(path, "no such file")
    if os.path.isdir(path):
        raise InputError(path, "is a folder, expected a point cloud or mesh file")
    if path.lower().endswith(".npy"):
        return _check_points(path, _load_npy(path))

    import trimesh

    try:
        # process=False: keep the file's vertices as they are (no merging of duplicates,
        # which would change the cloud being evaluated).
        loaded = trimesh.load(path, process=False)
    except NotImplementedError:
        raise InputError(path, "unsupported file type (use PLY, OBJ, STL, OFF, GLB or .npy)") from None
    except Exception as e:  # trimesh raises many kinds of error for malformed files
        raise InputError(path, f"cannot read point cloud or mesh ({type(e).__name__}: {e})") from None

    if isinstance(loaded, trimesh.Scene):
        geometries = list(loaded.geometry.values())
        if not geometries:
            raise InputError(path, "the point cloud is empty")
        meshes = [g for g in geometries if isinstance(g, trimesh.Trimesh) and len(g.faces)]
        if meshes and len(meshes) == len(geometries):
            loaded = trimesh.util.concatenate(meshes)
        elif not meshes:
            loaded = trimesh.PointCloud(np.concatenate([np.asarray(g.vertices) for g in geometries]))
        else:
            raise InputError(path, "mixes meshes and point clouds; evaluate one kind per file")

    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))))
    vertices = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(faces):
        _check_points(path, vertices)
        try:
            return sample_surface(vertices, faces, mesh_samples, seed=seed)
        except ValueError as e:
            raise InputError(path, str(e)) from None
    return _check_points(path, vertices)


def load_depth_map(path: str | os.PathLike) -> np.ndarray:
    """A single-channel depth map as float64 [H,W] from ``.pfm`` or ``.npy`` (values kept exactly)."""
    path = os.fspath(path)
    if path.lower().endswith(".pfm"):
        depth = read_pfm(path)
    elif path.lower().endswith(".npy"):
        depth = _load_npy(path)
    else:
        raise InputError(path, "unsupported depth map type (use .pfm or .npy)")
    depth = np.asarray(depth)
    if depth.ndim == 3 and depth.shape[2] == 1:
        depth = depth[:, :, 0]
    if depth.ndim != 2:
        raise InputError(path, f"expected a single-channel [H,W] depth map, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.floating) and not np.issubdtype(depth.dtype, np.integer):
        raise InputError(path, f"depth values must be numbers, got dtype {depth.dtype}")
    return depth.astype(np.float64)
