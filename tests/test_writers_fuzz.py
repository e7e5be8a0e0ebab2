"""Property tests, second part: the ONNX metadata reader and model-file inspector
fed arbitrary or mutated input raise only their clean errors; the PFM and PLY
writers round-trip any array bit for bit (NaN and infinities included), or refuse
it with ValueError before writing."""
from __future__ import annotations

import os
import tempfile

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from onnx_factory import contract_model, external_data_model
from test_parsers_fuzz import mutated

from pvamvs.core.errors import InputError
from pvamvs.core.onnx_contract import REQUIRED_KEYS, ModelInfo
from pvamvs.core.onnx_file import inspect_onnx_file
from pvamvs.core.pfm import encode_pfm, read_pfm, write_pfm
from pvamvs.core.ply import read_ply, write_ply

FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# ---- ModelInfo.from_metadata ------------------------------------------------------------------

VALID_META = ModelInfo("vamvsnet", 5, (192, 96), -1, "inverse", 2, "ab" * 32, 0.5).to_metadata()
NASTY_VALUES = st.sampled_from(["", " ", "0", "-1", "1", "3", "192,96", "192,", ",", "1e999", "nan", "inf", "-0", "0.5", "1.0",
                                "1" * 5000, "１２", "٣", "3\n", "\x00", "2,-3", "9" * 30, "True", "0x10", "1_000"])
META_VALUES = st.one_of(NASTY_VALUES, st.text(max_size=20))


@st.composite
def metadata(draw):
    if draw(st.booleans()):
        return draw(st.dictionaries(st.one_of(st.sampled_from([*REQUIRED_KEYS, "pva.fusion_conf"]), st.text(max_size=12)),
                                    META_VALUES, max_size=10))
    meta = dict(VALID_META)
    for key in draw(st.lists(st.sampled_from(sorted(meta)), max_size=4)):
        if draw(st.booleans()):
            meta[key] = draw(META_VALUES)
        else:
            meta.pop(key, None)
    return meta


@FUZZ
@given(meta=metadata())
def test_fuzz_model_metadata(meta):
    try:
        info = ModelInfo.from_metadata(meta)
    except ValueError as e:
        assert "\n" not in str(e) and len(str(e)) < 300, str(e)[:400]
        return
    assert info.views >= 2 and min(info.depths) > 0 and info.format <= 2
    assert info.fusion_conf is None or 0 <= info.fusion_conf < 1
    assert ModelInfo.from_metadata(info.to_metadata()) == info


def test_valid_metadata_round_trips():
    assert ModelInfo.from_metadata(VALID_META).to_metadata() == VALID_META


# ---- inspect_onnx_file ------------------------------------------------------------------------

REAL_MODELS = {
    "contract": contract_model().SerializeToString(),
    "external": external_data_model("weights.bin").SerializeToString(),
}


def inspect(data: bytes):
    folder = tempfile.mkdtemp()
    path = os.path.join(folder, "m.onnx")
    try:
        with open(path, "wb") as f:
            f.write(data)
        return inspect_onnx_file(path)
    except InputError as e:
        assert e.path == path and "\n" not in str(e), str(e)[:300]
        return None
    finally:
        os.remove(path)
        os.rmdir(folder)


def test_real_models_pass_inspection():
    assert inspect(REAL_MODELS["contract"]).external_locations == []
    assert inspect(REAL_MODELS["external"]).external_locations == ["weights.bin"]


@FUZZ
@given(data=st.one_of(mutated(REAL_MODELS["contract"]), mutated(REAL_MODELS["external"]), st.binary(max_size=300)))
def test_fuzz_onnx_file_inspection(data):
    inspect(data)


@FUZZ
@given(which=st.sampled_from(sorted(REAL_MODELS)), cut=st.integers(0, 10**6))
def test_fuzz_truncated_models(which, cut):
    good = REAL_MODELS[which]
    inspect(good[: cut % (len(good) + 1)])


# ---- PFM round trip ---------------------------------------------------------------------------

FLOATS = hnp.from_dtype(np.dtype(np.float32), allow_nan=True, allow_infinity=True, allow_subnormal=True)
SHAPES = st.one_of(hnp.array_shapes(min_dims=2, max_dims=2, min_side=0, max_side=12),
                   st.tuples(st.integers(0, 8), st.integers(0, 8), st.just(3)))


@FUZZ
@given(arr=hnp.arrays(np.float32, SHAPES, elements=FLOATS), big_endian=st.booleans())
def test_fuzz_pfm_round_trip(arr, big_endian):
    """Every finite, infinite or NaN float32 (payload included) comes back bit for bit;
    an empty array is refused before anything is written."""
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "x.pfm")
        if arr.size == 0:
            try:
                write_pfm(path, arr)
            except ValueError as e:
                assert "empty" in str(e)
                assert os.listdir(d) == []
                return
            raise AssertionError("an empty PFM was written")
        if big_endian:  # the reader's other byte order, written by hand
            h, w = arr.shape[:2]
            kind = b"PF" if arr.ndim == 3 else b"Pf"
            with open(path, "wb") as f:
                f.write(kind + f"\n{w} {h}\n1.0\n".encode() + np.flipud(arr).astype(">f4").tobytes())
        else:
            write_pfm(path, arr)
            assert os.listdir(d) == ["x.pfm"]
        back = read_pfm(path)
        assert back.dtype == np.float32 and back.shape == arr.shape
        assert back.view(np.uint32).tobytes() == np.ascontiguousarray(arr).view(np.uint32).tobytes()


def test_pfm_refuses_other_shapes():
    for bad in (np.zeros(3, np.float32), np.zeros((2, 2, 2), np.float32), np.zeros((2, 2, 3, 1), np.float32)):
        try:
            encode_pfm(bad)
        except ValueError:
            continue
        raise AssertionError(bad.shape)


# ---- PLY round trip ---------------------------------------------------------------------------

@st.composite
def clouds(draw):
    n = draw(st.integers(0, 40))
    pts = draw(hnp.arrays(np.float32, (n, 3), elements=FLOATS))
    colors = draw(st.one_of(st.none(), hnp.arrays(np.uint8, (n, 3))))
    normals = draw(st.one_of(st.none(), hnp.arrays(np.float32, (n, 3), elements=FLOATS)))
    return pts, colors, normals


@FUZZ
@given(cloud=clouds())
def test_fuzz_ply_round_trip(cloud):
    pts, colors, normals = cloud
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "c.ply")
        write_ply(path, pts, colors, normals)
        assert os.listdir(d) == ["c.ply"]
        back, back_colors = read_ply(path)
        assert back.shape == pts.shape and back.dtype == np.float32
        assert back.view(np.uint32).tobytes() == pts.view(np.uint32).tobytes()
        if colors is None:
            assert back_colors is None
        else:
            assert back_colors is not None and np.array_equal(back_colors, colors)


@FUZZ
@given(n=st.integers(1, 20), m=st.integers(0, 20))
def test_fuzz_ply_mismatched_colours_are_refused(n, m):
    assume(n != m)
    with tempfile.TemporaryDirectory() as d:
        try:
            write_ply(os.path.join(d, "c.ply"), np.zeros((n, 3), np.float32), np.zeros((m, 3), np.uint8))
        except ValueError:
            assert os.listdir(d) == []
            return
        raise AssertionError("mismatched colours were written")
