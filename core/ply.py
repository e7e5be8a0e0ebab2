"""Point clouds as PLY, through trimesh.

``write_ply(path, points, colors=None, normals=None) -> None``
    Binary little-endian PLY: ``x y z`` float32, then ``nx ny nz`` float32 when
    normals are given, then ``red green blue`` uint8 when colours are given. Written
    to a temporary name and renamed, so a crash never leaves half a file. Opens in
    trimesh, Open3D and MeshLab (trimesh adds an empty ``face`` element).
``read_ply(path) -> (points float32 [N,3], colors uint8 [N,3] | None)``
    Any PLY trimesh reads; raises ``InputError`` naming the file otherwise.
"""
from __future__ import annotations

import os

import numpy as np

from pvamvs.core.atomic import atomic_path
from pvamvs.core.errors import InputError


def write_ply(
    path: str | os.PathLike,
    points: np.ndarray,
    colors: np.ndarray | None = None,
    normals: np.ndarray | None = None,
) -> None:
    import trimesh  # here, not at the top: importing it takes ~1 s

    pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    attrs = {}
    if colors is not None:
        rgb = np.asarray(colors)
        if rgb.shape != pts.shape:
            raise ValueError(f"colors must be [N,3] like points {pts.shape}, got {rgb.shape}")
        rgb = rgb.astype(np.uint8)
        # Plain red/green/blue attributes: trimesh's own vertex colours add alpha.
        attrs = {"red": rgb[:, 0], "green": rgb[:, 1], "blue": rgb[:, 2]}
    kwargs = {}
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float32)
        if nrm.shape != pts.shape:
            raise ValueError(f"normals must be [N,3] like points {pts.shape}, got {nrm.shape}")
        kwargs["vertex_normals"] = nrm
    mesh = trimesh.Trimesh(
        vertices=pts, faces=np.zeros((0, 3), np.int64), process=False, validate=False, vertex_attributes=attrs, **kwargs
    )
    data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=normals is not None)
    with atomic_path(path, suffix=".ply") as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def read_ply(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
    import trimesh

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(path, "no such PLY file")
    try:
        geom = trimesh.load(path, file_type="ply", process=False)
    except Exception as e:  # trimesh raises many types for malformed files
        raise InputError(path, f"cannot read PLY ({type(e).__name__}: {str(e)[:80]})") from None
    if isinstance(geom, trimesh.Scene) and not geom.geometry:
        # trimesh turns a PLY with zero vertices into an empty scene.
        return np.zeros((0, 3), np.float32), None
    verts = getattr(geom, "vertices", None)
    if verts is None:
        raise InputError(path, "PLY holds no vertices")
    pts = np.asarray(verts, dtype=np.float32).reshape(-1, 3)
    raw = geom.metadata.get("_ply_raw", {}).get("vertex", {}).get("data") if hasattr(geom, "metadata") else None
    colors = None
    if raw is not None and raw.dtype.names and {"red", "green", "blue"} <= set(raw.dtype.names):
        colors = np.stack([raw["red"], raw["green"], raw["blue"]], axis=1).astype(np.uint8).reshape(-1, 3)
    return pts, colors
