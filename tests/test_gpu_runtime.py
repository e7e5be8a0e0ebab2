"""The runtime's GPU path, checked without a GPU: which graph each provider gets,
TensorRT's engine cache settings, and I/O binding with the inputs and cached
features kept as OrtValues (the CPU provider's, here), against plain runs."""
from __future__ import annotations

import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx_factory import contract_model, save

from pvamvs.core.errors import InputError
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.device_io import DeviceBank, take_graph
from pvamvs.runtime.graph_choice import choose_graph, companion_path
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.providers import CPU, CUDA, PROVIDERS, TENSORRT, choose_providers, preferred_graph, session_providers

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "bench"))
from common import random_views  # noqa: E402

SOURCE = {"pva.source_sha256": "ab" * 32}


def pair(tmp_path, planes_meta=None, reference_meta=None):
    """NAME.onnx (planes) and NAME.reference.onnx: tiny contract graphs, one model."""
    planes = save(contract_model(meta={**SOURCE, "pva.graph": "planes", **(planes_meta or {})}), tmp_path / "m.onnx")
    reference = save(contract_model(meta={**SOURCE, "pva.graph": "reference", **(reference_meta or {})}), tmp_path / "m.reference.onnx")
    return str(planes), str(reference)


def test_each_provider_has_its_graph():
    assert preferred_graph(CPU) == "planes"
    assert preferred_graph(PROVIDERS["openvino"]) == "planes"
    assert preferred_graph(CUDA) == "reference" and preferred_graph(TENSORRT) == "reference"


def test_companion_names():
    assert companion_path("a/m.onnx", "reference") == "a/m.reference.onnx"
    assert companion_path("a/m.reference.onnx", "planes") == "a/m.onnx"
    assert companion_path("a/m-fp16.reference.onnx", "reference") == "a/m-fp16.reference.onnx"


def test_gpu_providers_take_the_reference_graph_beside_the_model(tmp_path):
    planes, reference = pair(tmp_path)
    for provider in (CUDA, TENSORRT):
        got = choose_graph(planes, provider)
        assert (got.path, got.graph) == (reference, "reference") and provider in got.note
    got = choose_graph(planes, CPU)
    assert (got.path, got.graph) == (planes, "planes")
    # given the reference file, the CPU goes back to the planes one
    got = choose_graph(reference, CPU)
    assert (got.path, got.graph) == (planes, "planes")


def test_a_lone_file_is_used_as_it_is_and_the_note_says_why(tmp_path):
    planes = str(save(contract_model(meta={**SOURCE, "pva.graph": "planes"}), tmp_path / "solo.onnx"))
    got = choose_graph(planes, CUDA)
    assert got.path == planes and got.graph == "planes" and "solo.reference.onnx" in got.note
    with pytest.raises(InputError, match="no reference graph beside it"):
        choose_graph(planes, CPU, "reference")
    # a file exported before pva.graph was recorded counts as planes
    old = str(save(contract_model(), tmp_path / "old.onnx"))
    assert choose_graph(old, CPU).graph == "planes"


def test_a_companion_of_another_model_is_not_taken(tmp_path):
    planes, reference = pair(tmp_path, reference_meta={"pva.source_sha256": "cd" * 32})
    assert choose_graph(planes, CUDA).path == planes
    with pytest.raises(InputError, match="metadata differs"):
        choose_graph(planes, CPU, "reference")
    planes, _ = pair(tmp_path / "p", reference_meta={"pva.precision": "fp16"})
    assert choose_graph(planes, CUDA).path == planes  # fp32 and fp16 are not one model


def test_depth_model_loads_the_graph_asked_for_and_says_so(tmp_path):
    planes, reference = pair(tmp_path)
    model = DepthModel(planes, provider="cpu", graph="reference", cache_dir=None)
    assert model.path == reference and model.graph == "reference" and model.precision == "fp32"
    assert "reference from m.reference.onnx (asked for)" in model.describe()
    record = model.graph_record()
    assert record["formulation"] == "reference" and record["file"] == reference and record["io_binding"] is False
    assert DepthModel(planes, provider="cpu", cache_dir=None).path == planes


def test_tensorrt_is_refused_where_onnxruntime_lacks_it():
    if TENSORRT in ort.get_available_providers():
        pytest.skip("this onnxruntime has TensorRT")
    with pytest.raises(InputError, match="provider tensorrt is not available"):
        choose_providers("tensorrt")


def test_tensorrt_engines_go_to_the_user_cache(tmp_path):
    got = session_providers([TENSORRT, CUDA, CPU], str(tmp_path))
    name, opts = got[0]
    assert name == TENSORRT and got[1][0] == CUDA and got[2] == CPU
    assert opts["trt_engine_cache_enable"] == "True" and opts["trt_engine_cache_path"] == str(tmp_path / "trt")
    assert os.path.isdir(tmp_path / "trt")
    assert session_providers([TENSORRT, CPU], None) == [TENSORRT, CPU]  # PVA_CACHE_DIR=off: no engine cache
    assert session_providers([CPU], str(tmp_path)) == [CPU]  # the CPU as before


def test_take_graph_is_valid_onnx_and_gathers_on_the_device():
    onnx.checker.check_model(onnx.load_from_string(take_graph()), full_check=True)
    session = ort.InferenceSession(take_graph(), providers=["CPUExecutionProvider"])
    bank = DeviceBank(ort, session, "cpu", capacity=3)
    rows = np.arange(2 * 4, dtype=np.float32).reshape(1, 2, 4, 1, 1)
    picked = bank.take([b"a", b"b", b"a"], ort.OrtValue.ortvalue_from_numpy(rows), [(b"a", 0), (b"b", 1)])
    assert np.array_equal(picked.numpy()[0, :, :, 0, 0], rows[0, [0, 1, 0], :, 0, 0])
    more = np.full((1, 2, 4, 1, 1), 9, np.float32)
    bank.take([b"b"], ort.OrtValue.ortvalue_from_numpy(more), [(b"c", 0), (b"d", 1)], want=False)
    # capacity 3, least recently used first out: "a" (used before "b") is gone
    assert list(bank.rows) == [b"b", b"c", b"d"] and b"a" not in bank
    assert np.array_equal(bank.take([b"d", b"b"]).numpy()[0, :, :, 0, 0], [[9] * 4, [4, 5, 6, 7]])


@pytest.fixture(scope="module")
def bundled_pair():
    """The bundled model (format 2, planes), plain and with I/O binding (CPU OrtValues)."""
    plain = DepthModel(bundled_model_path(), provider="cpu")
    bound = DepthModel(bundled_model_path(), provider="cpu", io_binding=True)
    return plain, bound


def test_io_binding_gives_the_plain_results_bit_for_bit(bundled_pair):
    plain, bound = bundled_pair
    assert bound.io_binding and not plain.io_binding and bound.caches_features
    assert "images and features kept on the device" in bound.describe()
    images, cams, hyp = random_views(3, 7, 64, 64, 192, 3.0)
    # sliding references (features reused) and one with a repeated source
    for ids in ([0, 1, 2, 3, 4], [1, 2, 3, 4, 5], [2, 3, 4, 5, 6], [6, 5, 5, 4, 0]):
        a = plain.infer([images[i] for i in ids], [cams[i] for i in ids], hyp)
        b = bound.infer([images[i] for i in ids], [cams[i] for i in ids], hyp)
        assert np.array_equal(a.depth, b.depth) and np.array_equal(a.confidence, b.confidence)
    assert bound.feature_stats == plain.feature_stats
    assert bound.feature_stats["reused"] > 0
    bound.clear_feature_cache()
    assert not bound._banks
