"""Write-to-temporary-then-rename, so an interrupted run leaves no corrupt file.

A write that runs out of room (``ENOSPC``: disk full, ``EDQUOT``: quota,
``EFBIG``: file-size limit) raises ``InputError`` naming the file, with the
temporary file removed: nothing half-written is left, and a rerun once there
is room again resumes (the finished views are kept).
"""
from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from typing import Iterator

from pvamvs.core.errors import InputError

NO_ROOM = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded", errno.EFBIG: "file too large (a file-size limit)"}


def no_room_error(path: str, e: OSError) -> InputError | None:
    """The InputError for a write that ran out of room, else None."""
    why = NO_ROOM.get(e.errno or 0)
    return InputError(path, f"cannot write: {why}; free some space and run again") if why else None


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[str]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    ``suffix`` keeps the extension for writers that choose the format by name
    (OpenCV, trimesh). On error the temporary file is removed; running out of
    room is an ``InputError`` naming ``path``.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    if suffix is None:
        suffix = os.path.splitext(path)[1]
    try:
        fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".part" + suffix, dir=folder)
    except OSError as e:
        raise (no_room_error(path, e) or e) from None
    try:
        os.close(fd)
        yield tmp
        # mkstemp makes the file private (0600); give the result the permissions
        # an ordinary open() would have (0666 minus the umask).
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        if isinstance(e, OSError) and (err := no_room_error(path, e)) is not None:
            raise err from None
        raise


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
