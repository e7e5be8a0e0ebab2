"""Model files from elsewhere: refused in one line before onnxruntime reads what they
point to (core.onnx_file), graphs whose shapes contradict their pva.* metadata
(core.onnx_contract.check_graph_shapes), and the optimised-graph cache
(runtime.session_cache)."""
from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import numpy as np
import onnxruntime as ort
import pytest
from onnx import helper
from onnx_factory import contract_graph, contract_model, external_data_model, feeds, save
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.errors import InputError
from pvamvs.runtime import onnx_model
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.onnx_model import DepthModel

SECRET = np.arange(4, dtype=np.float32) + 42.0  # what the "outside" file holds
TORCH = "torch"


@pytest.fixture()
def scene(tmp_path):
    return write_scene(tmp_path / "scene", n_views=3, size=(64, 64))


def infer(model, scene, out, *extra):
    return run_cmd("pva-infer", "--onnx", str(model), str(scene), "-o", str(out), "--no-fusion", "--threads", "1", *extra, check=False)


def assert_one_line_error(proc, path, needle, out=None):
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"pva-infer: error: {path}: "), lines[0]
    assert needle in lines[0], lines[0]
    if out is not None:
        assert not os.path.exists(out), "a refused model must leave no output folder"


def no_onnxruntime(monkeypatch):
    """Make any onnxruntime session creation fail the test: the refusal must come first."""
    def refuse(*a, **k):
        raise AssertionError("onnxruntime was asked to read the file")
    monkeypatch.setattr(onnx_model.ort, "InferenceSession", refuse)


# ---- external data outside the model's folder ---------------------------------------------

def hostile_model(tmp_path, kind: str):
    """(model path, the outside file it names): a model in tmp/model/ whose external
    tensor lives in tmp/outside/secret.bin, reached by ``kind``."""
    outside = tmp_path / "outside"
    outside.mkdir(exist_ok=True)
    secret = outside / "secret.bin"
    secret.write_bytes(SECRET.tobytes())
    folder = tmp_path / f"model-{kind}"
    folder.mkdir()
    if kind == "absolute":
        loc = str(secret)
    elif kind == "dotdot":
        loc = os.path.relpath(secret, folder)
    elif kind == "link":  # a file link inside the folder that leads out
        os.symlink(secret, folder / "weights.bin")
        loc = "weights.bin"
    elif kind == "folder-link":  # a folder link inside the folder that leads out
        os.symlink(outside, folder / "data")
        loc = "data/secret.bin"
    elif kind == "inside":
        (folder / "weights.bin").write_bytes(SECRET.tobytes())
        loc = "weights.bin"
    else:
        raise ValueError(kind)
    return save(external_data_model(loc), folder / "m.onnx"), secret


OUTSIDE = ["absolute", "dotdot", "link", "folder-link"]


@pytest.mark.parametrize("kind", OUTSIDE)
def test_external_data_outside_the_folder_is_refused_before_onnxruntime(tmp_path, monkeypatch, kind):
    path, _ = hostile_model(tmp_path, kind)
    no_onnxruntime(monkeypatch)
    with pytest.raises(InputError) as e:
        DepthModel(path, cache_dir=None)
    assert e.value.path == str(path)
    assert "outside the model's folder" in e.value.message and "\n" not in str(e.value)


@pytest.mark.parametrize("loc, needle", [("a\0b", "is not a file name"), ("", "outside the model's folder"),
                                          ("c:w.bin", "outside the model's folder"), ("a/../../w.bin", "outside")])
def test_odd_external_data_locations(tmp_path, loc, needle):
    path = save(external_data_model(loc), tmp_path / "m.onnx")
    with pytest.raises(InputError, match=needle):
        DepthModel(path, cache_dir=None)


def test_external_data_refusal_from_the_command_line(tmp_path, scene):
    path, _ = hostile_model(tmp_path, "dotdot")
    out = tmp_path / "out"
    assert_one_line_error(infer(path, scene, out), path, "outside the model's folder; refused", out)


def test_external_data_inside_the_folder_is_read(tmp_path):
    path, _ = hostile_model(tmp_path, "inside")
    model = DepthModel(path, cache_dir=None)
    (w,) = model.session.run(["w_out"], feeds())
    np.testing.assert_array_equal(w, SECRET)


BARE_ORT = """
import json, sys
import numpy as np, onnxruntime as ort
out = {}
for kind, path in json.loads(sys.argv[1]).items():
    try:
        s = ort.InferenceSession(path)
        out[kind] = s.run(["w_out"], {"images": np.zeros((1, 3, 3, 32, 32), np.float32),
            "src_rot": np.zeros((1, 2, 3, 3), np.float32), "src_trans": np.zeros((1, 2, 3), np.float32),
            "depth_values": np.ones((1, 8), np.float32)})[0].tolist()
    except Exception as e:
        out[kind] = "refused: " + str(e).splitlines()[0][:200]
print(json.dumps({"version": ort.__version__, "cases": out}))
"""


def bare_onnxruntime(python: str, paths: dict) -> dict:
    import json

    proc = subprocess.run([python, "-c", BARE_ORT, json.dumps({k: str(p) for k, p in paths.items()})],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_onnxruntime_itself_follows_the_locations(tmp_path):
    """The threat is real: onnxruntime, given the file directly, reads the file a
    location names. Every release reads one inside the folder. onnxruntime 1.17.3
    (inside pyproject's range) also reads a ``..`` path, a file link and a folder
    link leading out (run with PVA_ORT_PYTHON naming an interpreter that has it:
    then this test requires those reads); 1.32 refuses them itself. This runtime
    refuses them whichever is installed (tests above)."""
    paths = {kind: hostile_model(tmp_path, kind)[0] for kind in ["inside", *OUTSIDE]}
    other = os.environ.get("PVA_ORT_PYTHON")
    got = bare_onnxruntime(other or sys.executable, paths)
    cases = got["cases"]
    assert cases["inside"] == SECRET.tolist()
    for kind in ("dotdot", "link", "folder-link"):
        if other:
            assert cases[kind] == SECRET.tolist(), (got["version"], kind, cases[kind])
        else:
            assert cases[kind] == SECRET.tolist() or cases[kind].startswith("refused"), cases[kind]


# ---- metadata that contradicts the graph ---------------------------------------------------

MISMATCH = {
    "views 3 on a 5-view graph": (dict(views=3, graph=dict(graph_views=5)), "pva.views says 3 but the graph takes 5 views"),
    "views 5 on a 3-view graph": (dict(views=5, graph=dict(graph_views=3)), "pva.views says 5 but the graph takes 3 views"),
    "depths 32 on a D=8 graph": (dict(depth=32, graph=dict(graph_depth=8)), "pva.depths says 32 but the graph takes D=8"),
}


@pytest.mark.parametrize("case", sorted(MISMATCH))
def test_metadata_that_contradicts_the_graph(tmp_path, scene, case):
    kw, needle = MISMATCH[case]
    views, depth = kw.get("views", 3), kw.get("depth", 8)
    g = contract_graph(views, depth, **kw["graph"])
    path = save(contract_model(views, depth, graph=g), tmp_path / "m.onnx")
    out = tmp_path / "out"
    assert_one_line_error(infer(path, scene, out), path, needle, out)


def test_source_count_that_contradicts_views(tmp_path, scene):
    g = contract_graph(3, 8)
    g.input[1].type.tensor_type.shape.dim[1].dim_value = 4  # src_rot [1, 4, 3, 3] with 3 views
    path = save(contract_model(3, 8, graph=g), tmp_path / "m.onnx")
    assert_one_line_error(infer(path, scene, tmp_path / "out"), path, "pva.views says 3 but the graph takes 4 source rotations")


@pytest.mark.parametrize("meta, needle", [
    ({"pva.views": "three"}, "bad pva.* metadata"),
    ({"pva.format": "9"}, "model format 9 is newer than this runtime's"),
    ({"pva.fusion_conf": "1.5"}, "pva.fusion_conf must be in [0, 1)"),
    ({"pva.depths": None}, "metadata lacks pva.depths"),
])
def test_bad_metadata_values(tmp_path, scene, meta, needle):
    path = save(contract_model(meta=meta), tmp_path / "m.onnx")
    assert_one_line_error(infer(path, scene, tmp_path / "out"), path, needle)


def test_wrong_input_names(tmp_path, scene):
    g = contract_graph()
    g.input[3].name = "depths"
    for node in g.node:
        node.input[:] = ["depths" if i == "depth_values" else i for i in node.input]
    path = save(contract_model(graph=g), tmp_path / "m.onnx")
    assert_one_line_error(infer(path, scene, tmp_path / "out"), path, "unexpected graph signature")


def test_a_contract_graph_runs(tmp_path, scene):
    """The tiny graph above is a real model: pva-infer runs it end to end."""
    path = save(contract_model(), tmp_path / "m.onnx")
    proc = infer(path, scene, tmp_path / "out", "--levels", "1")
    assert proc.returncode == 0, proc.stderr
    assert len(list((tmp_path / "out" / "depth_est").glob("*.pfm"))) == 3


# ---- custom operators ----------------------------------------------------------------------

@pytest.mark.parametrize("where", ["node", "opset"])
def test_custom_operator_domain_is_refused(tmp_path, scene, monkeypatch, where):
    extra = [helper.make_node("Evil", ["depth"], ["evil_out"], domain="com.example.evil")] if where == "node" else []
    model = contract_model(graph=contract_graph(extra_nodes=extra), extra_opsets=[helper.make_opsetid("com.example.evil", 1)])
    path = save(model, tmp_path / "m.onnx")
    assert_one_line_error(infer(path, scene, tmp_path / "out"), path, "custom operator domain 'com.example.evil' refused")
    no_onnxruntime(monkeypatch)
    with pytest.raises(InputError, match="custom operator domain"):
        DepthModel(path, cache_dir=None)


# ---- files that are not models -------------------------------------------------------------

def not_models(tmp_path):
    good = contract_model().SerializeToString()
    rng = np.random.default_rng(0)
    files = {
        "empty": (b"", "not an ONNX model: empty file"),
        "truncated": (good[: len(good) // 2], "not an ONNX model (malformed protobuf"),
        "random bytes": (rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), "not an ONNX model"),
        "text": (b"hello, I am a model\n" * 10, "not an ONNX model"),
    }
    out = {}
    for name, (data, needle) in files.items():
        p = tmp_path / f"{name.replace(' ', '_')}.onnx"
        p.write_bytes(data)
        out[name] = (p, needle)
    z = tmp_path / "archive.onnx"
    with zipfile.ZipFile(z, "w") as f:
        f.writestr("model.onnx", good)
    out["zip"] = (z, "not an ONNX model: a zip archive")
    return out


@pytest.mark.parametrize("name", ["empty", "truncated", "random bytes", "text", "zip"])
def test_files_that_are_not_models(tmp_path, scene, name):
    path, needle = not_models(tmp_path)[name]
    out = tmp_path / "out"
    assert_one_line_error(infer(path, scene, out), path, needle, out)


@pytest.mark.torch
@pytest.mark.parametrize("zipped", [True, False])
def test_a_torch_checkpoint_given_as_model(tmp_path, scene, zipped):
    torch = pytest.importorskip(TORCH)
    path = tmp_path / "model.onnx"
    torch.save({"model": {"w": torch.zeros(3)}, "epoch": 1}, path, _use_new_zipfile_serialization=zipped)
    needle = "a zip archive (a PyTorch checkpoint?" if zipped else "a Python pickle (a PyTorch checkpoint?"
    out = tmp_path / "out"
    assert_one_line_error(infer(path, scene, out), path, needle, out)


def test_truncated_at_every_length_is_an_input_error(tmp_path):
    """Every prefix of a real model is refused cleanly (one line), here or by onnxruntime."""
    good = contract_model().SerializeToString()
    p = tmp_path / "m.onnx"
    for n in range(0, len(good), max(1, len(good) // 97)):
        p.write_bytes(good[:n])
        with pytest.raises(InputError) as e:
            DepthModel(p, cache_dir=None)
        assert "\n" not in str(e.value)


# ---- the optimised-graph cache -------------------------------------------------------------

def cache_files(folder):
    ort_dir = folder / "ort"
    return sorted(ort_dir.iterdir()) if ort_dir.is_dir() else []


def bundled_inputs(seed: int):
    from pvamvs.core.camera import Camera

    rng = np.random.default_rng(seed)
    images = [rng.random((64, 64, 3), dtype=np.float32) for _ in range(5)]
    K = np.array([[60.0, 0, 32], [0, 60, 32], [0, 0, 1]])
    cams = []
    for i in range(5):
        E = np.eye(4)
        E[0, 3] = -0.05 * i
        cams.append(Camera(K, E, 1.0, 0.01, 192))
    return images, cams, np.linspace(1.0, 2.0, 192, dtype=np.float32)


def test_second_load_comes_from_the_cache_with_identical_outputs(tmp_path):
    first = DepthModel(bundled_model_path(), threads=1, cache_dir=str(tmp_path))
    assert first.graph_source == "optimised, cached"
    [cached] = cache_files(tmp_path)
    second = DepthModel(bundled_model_path(), threads=1, cache_dir=str(tmp_path))
    assert second.graph_source == "cache"
    assert cache_files(tmp_path) == [cached]
    for seed in (0, 1):
        a, b = first.infer(*bundled_inputs(seed)), second.infer(*bundled_inputs(seed))
        assert a.depth.tobytes() == b.depth.tobytes() and a.confidence.tobytes() == b.confidence.tobytes()


def test_a_damaged_cache_file_is_ignored_and_replaced(tmp_path):
    path = save(contract_model(), tmp_path / "m.onnx")
    cache = tmp_path / "cache"
    reference = DepthModel(path, cache_dir=str(cache))
    [cached] = cache_files(cache)
    good = cached.read_bytes()
    expected = reference.session.run(None, feeds())
    for damage in (b"", good[: len(good) // 2], b"\x00garbage" * 50):
        cached.write_bytes(damage)
        model = DepthModel(path, cache_dir=str(cache))
        assert model.graph_source == "optimised, cached"
        assert cache_files(cache) == [cached] and cached.read_bytes() == good
        for x, y in zip(model.session.run(None, feeds()), expected):
            assert x.tobytes() == y.tobytes()
        assert DepthModel(path, cache_dir=str(cache)).graph_source == "cache"
    assert not [p for p in (cache / "ort").iterdir() if p.name.endswith(".part")]


@pytest.mark.parametrize("value", ["off", "0", "none", ""])
def test_cache_dir_off_disables_the_cache(tmp_path, monkeypatch, value):
    path = save(contract_model(), tmp_path / "m.onnx")
    monkeypatch.setenv("PVA_CACHE_DIR", value)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    for _ in range(2):
        assert DepthModel(path).graph_source == "optimised"
    assert not (tmp_path / "xdg").exists() and not (tmp_path / "home").exists()


def test_cache_dir_from_the_environment(tmp_path, monkeypatch):
    path = save(contract_model(), tmp_path / "m.onnx")
    monkeypatch.setenv("PVA_CACHE_DIR", str(tmp_path / "c"))
    assert DepthModel(path).graph_source == "optimised, cached"
    assert DepthModel(path).graph_source == "cache"
    assert len(cache_files(tmp_path / "c")) == 1


def test_an_unwritable_cache_folder_still_loads(tmp_path):
    path = save(contract_model(), tmp_path / "m.onnx")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert DepthModel(path, cache_dir=str(blocker)).graph_source == "optimised"


def test_ort_version_in_the_key(tmp_path, monkeypatch):
    """A cache made by another onnxruntime is not used (its name differs)."""
    path = save(contract_model(), tmp_path / "m.onnx")
    DepthModel(path, cache_dir=str(tmp_path / "c"))
    monkeypatch.setattr(ort, "__version__", ort.__version__ + ".other")
    assert DepthModel(path, cache_dir=str(tmp_path / "c")).graph_source == "optimised, cached"
    assert len(cache_files(tmp_path / "c")) == 2
