"""What a previous run into the same output folder already did.

After all outputs of a reference view are written, ``OUT/.pva/views/%08d.json``
records a key of everything that determines them (model file hash, options,
source list, cameras and image files) and the files with their sizes. A rerun
with the same key skips the view; outputs without a matching record belong to
someone else (another model or other parameters, or the user) and are only
replaced with ``--overwrite``.
"""
from __future__ import annotations

import glob
import hashlib
import json
import os

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.runtime.scene import Scene

MARKER = ".pva"


def view_key(model_sha: str, settings: dict, scene: Scene, ids: list[int]) -> str:
    """Hash of the inputs of one reference view's outputs."""
    views: list[dict] = []
    parts = {"model": model_sha, "settings": settings, "ids": ids, "views": views}
    for vid in ids:
        v = scene.views[vid]
        c = v.camera
        st = os.stat(v.image_path)
        views.append(
            {
                "image": os.path.abspath(v.image_path),
                "size": st.st_size,
                "mtime_ns": st.st_mtime_ns,
                "K": c.K.round(12).tolist(),
                "E": c.extrinsic.round(12).tolist(),
                "depth": [c.depth_min, c.depth_interval, c.depth_num, c.depth_max],
                "distortion": None if v.distortion is None else list(map(float, v.distortion)),
            }
        )
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def record_path(out_dir: str, ref: int) -> str:
    return os.path.join(out_dir, MARKER, "views", f"{ref:08d}.json")


def is_complete(out_dir: str, ref: int, key: str) -> bool:
    try:
        with open(record_path(out_dir, ref)) as f:
            rec = json.load(f)
    except (OSError, ValueError):
        return False
    if rec.get("key") != key:
        return False
    files = rec.get("files", {})
    return bool(files) and all(os.path.isfile(p) and os.path.getsize(p) == n for p, n in files.items())


def mark_complete(out_dir: str, ref: int, key: str, files: list[str]) -> None:
    os.makedirs(os.path.dirname(record_path(out_dir, ref)), exist_ok=True)
    rec = {"key": key, "files": {p: os.path.getsize(p) for p in files}}
    write_bytes_atomic(record_path(out_dir, ref), json.dumps(rec, indent=1).encode())


def is_pva_output(out_dir: str) -> bool:
    return os.path.isdir(os.path.join(out_dir, MARKER))


def remove_partials(out_dir: str) -> int:
    """Temporary files an interrupted run left behind (see runtime.atomic)."""
    n = 0
    for p in glob.glob(os.path.join(out_dir, "**", ".*.part*"), recursive=True):
        try:
            os.remove(p)
            n += 1
        except OSError:
            pass
    return n
