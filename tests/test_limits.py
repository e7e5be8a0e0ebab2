"""Resource limits: image headers declaring enormous sizes (decompression bombs) and
a full disk (ENOSPC / EDQUOT / EFBIG) give the one-line error and leave nothing
half-written; the run resumes once there is room."""
from __future__ import annotations

import errno
import json
import os
import resource
import signal
import struct
import zlib

import cv2
import numpy as np
import pytest
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core import images as images_mod
from pvamvs.core.atomic import atomic_path, write_bytes_atomic
from pvamvs.core.errors import InputError
from pvamvs.core.images import image_size, load_image
from pvamvs.core.ply import write_ply
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.onnx_model import DepthModel


def one_line_error(proc, cmd: str, path, needle: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if ": error: " in ln]
    assert len(errors) == 1, proc.stderr
    assert errors[0].startswith(f"{cmd}: error: {path}: "), errors[0]
    assert needle in errors[0], errors[0]
    return errors[0]


# ---- decompression bombs --------------------------------------------------------------------

def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def bomb_png(width: int, height: int) -> bytes:
    """A valid PNG header declaring width x height RGB, with one tiny compressed row."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr) + png_chunk(b"IDAT", zlib.compress(b"\x00" * 64))
            + png_chunk(b"IEND", b""))


def bomb_jpeg(width: int, height: int) -> bytes:
    ok, data = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    assert ok
    raw = bytearray(data.tobytes())
    i = raw.index(b"\xff\xc0")
    raw[i + 5:i + 9] = struct.pack(">HH", height, width)
    return bytes(raw)


@pytest.fixture()
def no_decoding(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("the pixels were decoded")
    monkeypatch.setattr(images_mod.cv2, "imdecode", refuse)


@pytest.mark.parametrize("kind", ["png", "jpeg"])
def test_a_header_declaring_a_huge_image_is_refused_before_decoding(tmp_path, no_decoding, kind):
    p = tmp_path / f"bomb.{'png' if kind == 'png' else 'jpg'}"
    p.write_bytes(bomb_png(100000, 100000) if kind == "png" else bomb_jpeg(60000, 60000))
    for read in (load_image, image_size):
        with pytest.raises(InputError) as e:
            read(p)
        assert e.value.path == str(p) and "\n" not in str(e.value)
        assert "declares" in e.value.message and "refused before decoding" in e.value.message
        assert ("100000x100000" if kind == "png" else "60000x60000") in e.value.message


def test_the_pixel_limit_comes_from_the_environment(tmp_path, monkeypatch):
    p = tmp_path / "small.png"
    cv2.imwrite(str(p), np.zeros((64, 96, 3), np.uint8))
    assert load_image(p).shape == (64, 96, 3)
    monkeypatch.setenv("PVA_MAX_IMAGE_PIXELS", "5000")
    with pytest.raises(InputError, match=r"declares 96x64 pixels .*\(PVA_MAX_IMAGE_PIXELS\)"):
        load_image(p)
    with pytest.raises(InputError, match="declares 96x64"):
        image_size(p)
    monkeypatch.setenv("PVA_MAX_IMAGE_PIXELS", "lots")
    with pytest.raises(InputError, match="PVA_MAX_IMAGE_PIXELS must be a positive number"):
        load_image(p)


def test_a_decoded_format_over_the_limit_is_refused(tmp_path, monkeypatch):
    """Formats without a header reader here (BMP) are checked after decoding."""
    p = tmp_path / "small.bmp"
    cv2.imwrite(str(p), np.zeros((64, 96, 3), np.uint8))
    monkeypatch.setenv("PVA_MAX_IMAGE_PIXELS", "5000")
    with pytest.raises(InputError, match=r"image is 96x64 pixels \(6,144\), over the limit of 5,000"):
        load_image(p)


def test_pva_infer_refuses_a_bomb_in_the_scene(tmp_path):
    scene = write_scene(tmp_path / "scene", n_views=3, size=(64, 64))
    bomb = scene / "images" / "00000001.png"
    bomb.write_bytes(bomb_png(100000, 100000))
    out = tmp_path / "out"
    proc = run_cmd("pva-infer", str(scene), "-o", str(out), check=False)
    line = one_line_error(proc, "pva-infer", bomb, "image header declares 100000x100000 pixels (10,000,000,000), over the limit of 268,435,456")
    assert "refused before decoding" in line
    assert not out.exists()


# ---- a full disk ----------------------------------------------------------------------------

@pytest.mark.parametrize("code, needle", [(errno.ENOSPC, "no space left on device"), (errno.EDQUOT, "disk quota exceeded"),
                                          (errno.EFBIG, "file too large")])
def test_running_out_of_room_is_an_input_error_and_leaves_nothing(tmp_path, code, needle):
    target = tmp_path / "depth.pfm"
    with pytest.raises(InputError) as e:
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as f:
                f.write(b"half")
            raise OSError(code, os.strerror(code))
    assert e.value.path == str(target) and needle in e.value.message
    assert os.listdir(tmp_path) == []


def test_other_write_errors_are_not_disguised(tmp_path):
    with pytest.raises(PermissionError):
        with atomic_path(tmp_path / "x.bin"):
            raise PermissionError(errno.EACCES, "denied")
    assert os.listdir(tmp_path) == []


def _limit_file_size(limit: int):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit gets EFBIG instead of a kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


def _write_limited(path, data: bytes, limit: int, writer: str = "bytes"):
    code = ("import sys, numpy as np\n"
            "from pvamvs.core.atomic import write_bytes_atomic\nfrom pvamvs.core.ply import write_ply\n"
            "from pvamvs.core.cli_support import run_cli\nimport argparse\n"
            "def run(a):\n"
            f"    if {writer!r} == 'bytes': write_bytes_atomic(sys.argv[1], b'x' * {len(data)})\n"
            f"    else: write_ply(sys.argv[1], np.zeros(({len(data)}, 3), np.float32))\n"
            "sys.exit(run_cli('writer', argparse.ArgumentParser(), run, []))\n")
    import subprocess
    import sys
    return subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, preexec_fn=_limit_file_size(limit))


@pytest.mark.parametrize("writer", ["bytes", "ply"])
def test_a_file_size_limit_in_a_real_process(tmp_path, writer):
    target = tmp_path / ("out.bin" if writer == "bytes" else "cloud.ply")
    proc = _write_limited(target, b"x" * 100000, 4096, writer)
    one_line_error(proc, "writer", target, "file too large")
    assert os.listdir(tmp_path) == []


def mixed_scene(root):
    """Views 0, 1, 3 at 64x64 and view 2 at 256x256 (its K scaled): view 2's depth
    map is 16x larger than the others' files."""
    scene = write_scene(root, n_views=4, size=(64, 64))
    img = cv2.imread(str(scene / "images" / "00000002.png"))
    cv2.imwrite(str(scene / "images" / "00000002.png"), cv2.resize(img, None, fx=4, fy=4, interpolation=cv2.INTER_CUBIC))
    cam = scene / "cams" / "00000002_cam.txt"
    lines = cam.read_text().splitlines()
    i = lines.index("intrinsic")
    for r in (1, 2):
        vals = [float(v) for v in lines[i + r].split()]
        lines[i + r] = " ".join(str(v * 4 if c < 3 else v) for c, v in enumerate(vals))
    cam.write_text("\n".join(lines) + "\n")
    return scene


@pytest.fixture(scope="module")
def warm_cache():
    """The bundled model's optimised graph in this run's cache, so that a process
    under a file-size limit reads it instead of writing it."""
    DepthModel(bundled_model_path(), threads=1)


def test_a_full_disk_mid_scene_stops_cleanly_and_the_run_resumes(tmp_path, warm_cache):
    scene = mixed_scene(tmp_path / "scene")
    out = tmp_path / "out"
    cmd = ["pva-infer", str(scene), "-o", str(out), "--threads", "1", "--no-preview", "--min-views", "1"]
    # 8 KiB: every file of views 0 and 1 fits; view 2's level-0 depth map (64x64 floats) does not.
    proc = run_cmd(*cmd, check=False, preexec_fn=_limit_file_size(8192))
    one_line_error(proc, "pva-infer", out / "depth_est" / "00000002.pfm", "cannot write: file too large")
    assert not list(out.rglob("*.part*")), "a temporary file was left"
    assert not (out / "depth_est" / "00000002.pfm").exists() and not (out / "summary.json").exists()
    done = sorted(p.stem for p in (out / ".pva" / "views").glob("*.json"))
    assert done == ["00000000", "00000001"]

    again = run_cmd(*cmd)  # room again: the two finished views are kept
    assert "2 resumed from an earlier run" in again.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["resumed"] == [0, 1] and sorted(v["ref"] for v in summary["views"]) == [2, 3]
    assert (out / "fused.ply").is_file() and not list(out.rglob("*.part*"))


def test_no_room_for_the_cloud(tmp_path, warm_cache):
    """Every view fits, the fused cloud does not: one line naming fused.ply; the rerun
    resumes all views and writes it."""
    scene = write_scene(tmp_path / "scene", n_views=4, size=(64, 64))
    out = tmp_path / "out"
    cmd = ["pva-infer", str(scene), "-o", str(out), "--threads", "1", "--no-preview", "--min-views", "1", "--conf", "0"]
    proc = run_cmd(*cmd, check=False, preexec_fn=_limit_file_size(2048))
    one_line_error(proc, "pva-infer", out / "fused.ply", "file too large")
    assert not (out / "fused.ply").exists() and not list(out.rglob("*.part*"))
    again = run_cmd(*cmd)
    assert "4 resumed from an earlier run" in again.stderr and (out / "fused.ply").stat().st_size > 2048


def test_write_helpers_under_no_room(tmp_path, monkeypatch):
    """write_ply and write_bytes_atomic map a failing write (here ENOSPC) to the one-line error."""
    import builtins

    real_open = builtins.open

    class Full:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

        def __enter__(self):
            return self

        def __exit__(self, *a):
            self.f.close()

    monkeypatch.setattr(builtins, "open", lambda p, mode="r", *a, **k: Full(real_open(p, mode, *a, **k)) if "w" in mode else real_open(p, mode, *a, **k))
    for fn, name in ((lambda p: write_bytes_atomic(p, b"abc"), "a.json"), (lambda p: write_ply(p, np.zeros((3, 3))), "c.ply")):
        with pytest.raises(InputError, match="no space left on device"):
            fn(tmp_path / name)
    monkeypatch.undo()
    assert os.listdir(tmp_path) == []
