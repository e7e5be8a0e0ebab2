"""What a previous run into the same output folder already did.

After all outputs of a reference view are written, ``OUT/.pva/views/%08d.json``
records a key of everything that determines them (model file hash, options,
source list, cameras and image files) and the files with their sizes. A rerun
with the same key skips the view; outputs without a matching record belong to
someone else (another model or other parameters, or the user) and are only
replaced with ``--overwrite``. Before its first file a view gets
``OUT/.pva/started/%08d.json`` with the key alone (removed once the view is
complete), so a rerun with the same key may replace what a killed run (driver
or cluster worker) left half done.

One run at a time: a run holds an advisory lock (``flock``) on ``OUT/.pva/lock``
from before it touches the folder until its summary is written; the file holds
its pid while it runs. A second run on the same folder, from another process or
another thread, stops at once with an ``InputError`` naming the folder and that
pid.
The lock goes with the process (a killed run leaves nothing to clean up). On a
system without ``fcntl`` (Windows) there is no lock.
"""
from __future__ import annotations

import contextlib
import fnmatch
import hashlib
import json
import os
import threading
import time
from typing import Iterator

from pvamvs.core.atomic import write_bytes_atomic
from pvamvs.core.errors import InputError
from pvamvs.runtime.scene import Scene

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None  # type: ignore[assignment]

MARKER = ".pva"
LOCK_FILE = "lock"
_held: dict[str, tuple[int, int]] = {}  # folder -> (thread holding its lock, nesting depth)
_held_guard = threading.Lock()
_PID_WAIT_S = 2.0  # how long a refused run waits for the holder's pid to appear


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


def record_path(out_dir: str, ref: int, stage: str = "views") -> str:
    return os.path.join(out_dir, MARKER, stage, f"{ref:08d}.json")


def _read_record(out_dir: str, ref: int, stage: str = "views") -> dict:
    try:
        with open(record_path(out_dir, ref, stage)) as f:
            rec = json.load(f)
    except (OSError, ValueError):
        return {}
    return rec if isinstance(rec, dict) else {}


def is_complete(out_dir: str, ref: int, key: str) -> bool:
    rec = _read_record(out_dir, ref)
    if rec.get("key") != key:
        return False
    files = rec.get("files", {})
    return bool(files) and all(os.path.isfile(p) and os.path.getsize(p) == n for p, n in files.items())


def is_started(out_dir: str, ref: int, key: str) -> bool:
    """Whether a run with this key began (or finished) the view: its files,
    whole or not, are that run's and a rerun may replace them."""
    return key in (_read_record(out_dir, ref, "started").get("key"), _read_record(out_dir, ref).get("key"))


def mark_started(out_dir: str, ref: int, key: str) -> None:
    path = record_path(out_dir, ref, "started")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    write_bytes_atomic(path, json.dumps({"key": key}).encode())


def mark_complete(out_dir: str, ref: int, key: str, files: list[str]) -> None:
    os.makedirs(os.path.dirname(record_path(out_dir, ref)), exist_ok=True)
    rec = {"key": key, "files": {p: os.path.getsize(p) for p in files}}
    write_bytes_atomic(record_path(out_dir, ref), json.dumps(rec, indent=1).encode())
    with contextlib.suppress(FileNotFoundError):
        os.remove(record_path(out_dir, ref, "started"))


def is_pva_output(out_dir: str) -> bool:
    return os.path.isdir(os.path.join(out_dir, MARKER))


def remove_partials(out_dir: str) -> int:
    """Temporary files an interrupted run left behind (see runtime.atomic)."""
    n = 0
    # os.walk, not glob's "**": that skips hidden folders such as .pva/started.
    for folder, _, names in os.walk(out_dir):
        for name in fnmatch.filter(names, ".*.part*"):
            try:
                os.remove(os.path.join(folder, name))
                n += 1
            except OSError:
                pass
    return n


def check_output_folder(out_dir: str, overwrite: bool) -> None:
    """Refuse a path that is not a folder, and (without ``overwrite``) a non-empty
    folder pva-infer did not make."""
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise InputError(out_dir, "output path exists and is not a folder")
    if os.path.isdir(out_dir) and os.listdir(out_dir) and not is_pva_output(out_dir) and not overwrite:
        raise InputError(out_dir, "output folder is not empty and was not made by pva-infer; pass --overwrite to write into it")


@contextlib.contextmanager
def locked_output(out_dir: str | os.PathLike, overwrite: bool = False) -> Iterator[None]:
    """Hold ``OUT/.pva/lock`` for the block (see the module docstring); nested
    use by the thread holding it is free."""
    out_dir = os.fspath(out_dir)
    check_output_folder(out_dir, overwrite)
    try:
        os.makedirs(os.path.join(out_dir, MARKER), exist_ok=True)
    except OSError as e:
        raise InputError(out_dir, f"cannot create output folder ({e.strerror or e})") from None
    key = os.path.realpath(out_dir)
    me = threading.get_ident()
    with _held_guard:
        owner, depth = _held.get(key, (None, 0))
        if owner == me:
            _held[key] = (me, depth + 1)
            nested = True
        else:
            nested = False
    if nested:
        try:
            yield
        finally:
            with _held_guard:
                _held[key] = (me, _held[key][1] - 1)
        return
    fd = _lock(out_dir)
    with _held_guard:
        _held[key] = (me, 1)
    try:
        yield
    finally:
        with _held_guard:
            _held.pop(key, None)
        if fd is not None:
            _unlock(fd)


def _lock(out_dir: str) -> int | None:
    if fcntl is None:
        return None
    path = os.path.join(out_dir, MARKER, LOCK_FILE)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise InputError(out_dir, f"cannot create the lock file {MARKER}/{LOCK_FILE} ({e.strerror or e})") from None
    # The holder writes its pid just after taking the lock, so a run that lost the
    # race by microseconds may find the file still empty: it reads again for a
    # moment, and takes the lock itself if the holder let go in the meantime.
    deadline = time.monotonic() + _PID_WAIT_S
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            break
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            if holder or time.monotonic() > deadline:
                os.close(fd)
                raise InputError(
                    out_dir,
                    f"output folder is in use by another run (pid {holder[:12] or 'unknown'}); "
                    "wait for it to finish or choose another output folder",
                ) from None
            time.sleep(0.01)
        except OSError:  # a file system without locks (ENOLCK, EINVAL): run unlocked
            os.close(fd)
            return None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except OSError:
        pass  # the lock holds without the pid
    return fd


def _unlock(fd: int) -> None:
    try:
        os.ftruncate(fd, 0)  # no stale pid for the next run's competitor to read
    except OSError:
        pass
    os.close(fd)  # releases the flock
