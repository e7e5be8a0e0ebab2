"""Property tests: every parser, fed random or mutated input, either parses or
raises the clean InputError - never another exception."""
import os
import struct
import tempfile

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pvamvs.core.errors import InputError
from pvamvs.core.mvsnet_files import read_cam_file, read_pair_file
from pvamvs.core.pfm import encode_pfm, read_pfm
from pvamvs.runtime import colmap_format as colmap
from pvamvs.runtime.middlebury_format import read_par_file

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

VALID_CAM = b"""extrinsic
1 0 0 0.1
0 1 0 0.2
0 0 1 0.3
0 0 0 1

intrinsic
100 0 32
0 110 24
0 0 1

0.5 0.01 192 2.42
"""
VALID_PAIR = b"3\n0\n2 1 0.5 2 0.1\n1\n2 0 0.5 2 0.3\n2\n1 0 0.2\n"
VALID_PAR = b"1\nimg.png 100 0 32 0 110 24 0 0 1 1 0 0 0 1 0 0 0 1 0.1 0.2 0.3\n"
VALID_CAMERAS_TXT = b"# comment\n1 PINHOLE 640 480 500 500 320 240\n2 SIMPLE_RADIAL 640 480 500 320 240 0.01\n"
VALID_IMAGES_TXT = b"1 1 0 0 0 0.1 0.2 0.3 1 a.png\n10.5 20.5 7 30 40 -1\n2 0.9 0.1 0 0 0 0 1 2 b.png\n\n"
VALID_POINTS_TXT = b"7 0.1 0.2 0.3 255 0 0 0.5 1 0 2 0\n"


def cameras_bin() -> bytes:
    return struct.pack("<Q", 1) + struct.pack("<iiQQ", 1, 1, 640, 480) + struct.pack("<4d", 500, 500, 320, 240)


def images_bin() -> bytes:
    body = struct.pack("<i7di", 1, 1, 0, 0, 0, 0.1, 0.2, 0.3, 1) + b"a.png\0" + struct.pack("<Q", 2)
    body += struct.pack("<ddq", 1.0, 2.0, 7) + struct.pack("<ddq", 3.0, 4.0, -1)
    return struct.pack("<Q", 1) + body


def points_bin() -> bytes:
    return struct.pack("<Q", 1) + struct.pack("<QdddBBBd", 7, 0.1, 0.2, 0.3, 1, 2, 3, 0.5) + struct.pack("<Q", 1) + struct.pack("<ii", 1, 0)


PARSERS = {
    "cam": (read_cam_file, VALID_CAM),
    "pair": (read_pair_file, VALID_PAIR),
    "par": (read_par_file, VALID_PAR),
    "pfm": (read_pfm, encode_pfm(np.arange(6, dtype=np.float32).reshape(2, 3))),
    "cameras.txt": (colmap.read_cameras_txt, VALID_CAMERAS_TXT),
    "images.txt": (colmap.read_images_txt, VALID_IMAGES_TXT),
    "points3D.txt": (colmap.read_points_txt, VALID_POINTS_TXT),
    "cameras.bin": (colmap.read_cameras_bin, cameras_bin()),
    "images.bin": (colmap.read_images_bin, images_bin()),
    "points3D.bin": (colmap.read_points_bin, points_bin()),
}


def parse(name: str, data: bytes):
    fn, _ = PARSERS[name]
    fd, path = tempfile.mkstemp()
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        return fn(path)
    except InputError as e:
        assert e.path == path and "\n" not in str(e)
        return None
    finally:
        os.remove(path)


def test_point_ids_past_int64_are_not_a_crash():
    """Found by the fuzzer: a points3D.bin id of 2^63 or more overflowed int64 (a
    traceback). Binary ids are read as images.bin's are (signed 64 bits); a text id
    past 64 bits is a one-line error."""
    data = bytearray(points_bin())
    data[8:16] = (2**63 + 154).to_bytes(8, "little")  # the first point's id
    ids, _ = parse("points3D.bin", bytes(data))
    assert ids[0] == 2**63 + 154 - 2**64
    huge = b"99999999999999999999"
    assert parse("points3D.txt", VALID_POINTS_TXT.replace(b"7 ", huge + b" ", 1)) is None
    assert parse("images.txt", VALID_IMAGES_TXT.replace(b" 7 ", b" " + huge + b" ", 1)) is None


def test_valid_inputs_parse():
    for name, (_, data) in PARSERS.items():
        assert parse(name, data) is not None, name


@st.composite
def mutated(draw, valid: bytes):
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "delete", "dup"]))
        if not data:
            data = bytearray(draw(st.binary(max_size=8)))
            continue
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] = draw(st.integers(0, 255))
        elif op == "cut":
            data = data[:i]
        elif op == "insert":
            data[i:i] = draw(st.sampled_from([b" ", b"\n", b"-", b"nan", b"1e999", b"x", b"0", b"\0", b"99999999999"]))
        elif op == "delete":
            j = draw(st.integers(i, min(len(data), i + 8)))
            del data[i:j]
        else:
            j = draw(st.integers(i, min(len(data), i + 16)))
            data[j:j] = data[i:j]
    return bytes(data)


def make_test(name):
    valid = PARSERS[name][1]

    @FUZZ
    @given(data=st.one_of(mutated(valid), st.binary(max_size=200)))
    def test(data):
        parse(name, data)

    test.__name__ = f"test_fuzz_{name.replace('.', '_')}"
    return test


for _name in PARSERS:
    globals()[f"test_fuzz_{_name.replace('.', '_')}"] = make_test(_name)
