"""The memory check before a run (runtime.memory, pipeline.infer.check_memory): a
scene whose largest view would not fit stops before anything is written, with
one line naming the largest --max-size that fits (by the same estimate)."""
from __future__ import annotations

import os

import pytest
from scene_factory import write_scene
from support import run_cmd

from pvamvs.core.errors import InputError
from pvamvs.pipeline import infer as pipeline_infer
from pvamvs.pipeline.infer import InferOptions, infer_scene, run_shape
from pvamvs.runtime import memory
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.memory import RunShape, available_bytes, network_bytes, parse_bytes, run_bytes
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene_loader import load_scene


@pytest.fixture(scope="module")
def model():
    return DepthModel(bundled_model_path(), threads=1)


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    return write_scene(tmp_path_factory.mktemp("memory") / "scene", n_views=4, size=(512, 384))


def test_the_estimate_grows_with_size_views_and_planes():
    base = network_bytes(640, 480, 5, 192)
    assert network_bytes(1280, 960, 5, 192) > 3.5 * base
    assert network_bytes(640, 480, 7, 192) > base and network_bytes(640, 480, 5, 96) < base
    one = RunShape(640, 480, 5, 192, levels=1, scene_views=5)
    assert run_bytes(one) >= base
    assert run_bytes(RunShape(640, 480, 5, 192, levels=3, scene_views=50)) > run_bytes(one)
    # a huge image decoded before --max-size brings it down: the decode transient counts
    big = RunShape(640, 480, 5, 192, source_pixels=12000 * 9000, base_pixels=640 * 480)
    assert run_bytes(big) > 12000 * 9000 * 20


@pytest.mark.parametrize("text, value", [("8G", 8 << 30), ("1500M", 1500 << 20), ("512k", 512 << 10), ("1.5GiB", 3 << 29),
                                         ("123456", 123456), ("2TB", 2 << 40)])
def test_parse_bytes(text, value):
    assert parse_bytes(text) == value


@pytest.mark.parametrize("text", ["", "lots", "-1G", "nan", "inf", "0"])
def test_parse_bytes_refuses(text):
    with pytest.raises(ValueError):
        parse_bytes(text)


def test_available_memory_sources(monkeypatch):
    monkeypatch.delenv(memory.MEMORY_LIMIT_ENV, raising=False)
    have, where = available_bytes()
    assert have is not None and have > 0 and where in ("MemAvailable", "the cgroup's limit")
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "64G")
    have, where = available_bytes()
    assert where == memory.MEMORY_LIMIT_ENV and 0 < have < 64 << 30
    assert have == pytest.approx((64 << 30) - memory.current_rss_bytes(), abs=64 << 20)
    monkeypatch.setenv(memory.MEMORY_LIMIT_ENV, "off")
    assert available_bytes()[0] is None


def test_cgroup_limits_are_read(tmp_path, monkeypatch):
    """cgroup v2 (memory.max, memory.current) and v1 (memory.limit_in_bytes), as the
    process's /proc/self/cgroup names them."""
    v2 = tmp_path / "v2"
    (v2 / "app").mkdir(parents=True)
    (v2 / "app" / "memory.max").write_text("2147483648\n")
    (v2 / "app" / "memory.current").write_text("1073741824\n")
    (v2 / "app" / "memory.stat").write_text("anon 1\ninactive_file 104857600\n")
    v1 = tmp_path / "v1"
    (v1 / "memory" / "job").mkdir(parents=True)
    (v1 / "memory" / "job" / "memory.limit_in_bytes").write_text("4294967296\n")
    (v1 / "memory" / "job" / "memory.usage_in_bytes").write_text("1073741824\n")
    unlimited = tmp_path / "none"
    (unlimited / "memory").mkdir(parents=True)
    (unlimited / "memory" / "memory.limit_in_bytes").write_text("9223372036854771712\n")
    real_open = open

    def fake_cgroup(text):
        def fake_open(path, *a, **k):
            return __import__("io").StringIO(text) if path == "/proc/self/cgroup" else real_open(path, *a, **k)
        return fake_open

    monkeypatch.setattr("builtins.open", fake_cgroup("0::/app\n"))
    assert memory._cgroup_free(str(v2)) == (1 << 30) + (100 << 20)
    monkeypatch.setattr("builtins.open", fake_cgroup("4:memory:/job\n0::/\n"))
    assert memory._cgroup_free(str(v1)) == 3 << 30
    monkeypatch.setattr("builtins.open", fake_cgroup("4:memory:/\n"))
    assert memory._cgroup_free(str(unlimited)) is None


def fake_free(monkeypatch, have: int):
    monkeypatch.setattr(pipeline_infer, "available_bytes", lambda: (have, "PVA_MEMORY_LIMIT"))


def test_a_run_that_does_not_fit_names_the_largest_max_size_that_does(model, scene_dir, tmp_path, monkeypatch):
    scene = load_scene(scene_dir)
    levels = 2
    full = run_bytes(run_shape(model, scene, levels, None))
    have = full // 3
    fake_free(monkeypatch, have)
    out = tmp_path / "out"
    with pytest.raises(InputError) as e:
        infer_scene(model, scene, out, InferOptions(levels=levels))
    msg = e.value.message
    assert e.value.path == scene.root and "\n" not in msg
    assert msg.startswith("not enough memory: a view at 512x384 (N=5, D=192) needs about ")
    fits = int(msg.rsplit("--max-size ", 1)[1].split()[0])
    assert fits % 32 == 0 and 32 <= fits < 512
    # by the estimate: the named size fits, the next multiple of 32 does not
    assert run_bytes(run_shape(model, scene, levels, fits)) <= have
    assert run_bytes(run_shape(model, scene, levels, fits + 32)) > have
    assert not out.exists(), "a refused run wrote something"
    # and the run goes through with it
    result = infer_scene(model, scene, out, InferOptions(levels=levels, max_size=fits, previews=False))
    assert len(result.views) == 4


def test_nothing_fits(model, scene_dir, tmp_path, monkeypatch):
    fake_free(monkeypatch, 1 << 20)
    with pytest.raises(InputError, match="it does not fit even at --max-size 32"):
        infer_scene(model, load_scene(scene_dir), tmp_path / "out", InferOptions(levels=1))


def test_a_run_that_fits_is_not_refused(model, tmp_path, monkeypatch):
    scene = load_scene(write_scene(tmp_path / "small", n_views=3, size=(64, 64)))
    fake_free(monkeypatch, run_bytes(run_shape(model, scene, 1, None)) + 1)
    assert len(infer_scene(model, scene, tmp_path / "out", InferOptions(levels=1, previews=False)).views) == 3


def test_pva_infer_refuses_under_a_memory_limit(scene_dir, tmp_path, model):
    """PVA_MEMORY_LIMIT in a real run: exit 2, one line, no output folder; the
    --max-size it names runs under the same limit."""
    out = tmp_path / "out"
    env = {**os.environ, "PVA_MEMORY_LIMIT": "400M"}
    cmd = ["pva-infer", str(scene_dir), "-o", str(out), "--threads", "1", "--levels", "1", "--no-fusion", "--no-preview"]
    proc = run_cmd(*cmd, check=False, env=env)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and errors[0].startswith(f"pva-infer: error: {scene_dir}: not enough memory: a view at 512x384"), errors
    assert "is free (PVA_MEMORY_LIMIT); --max-size " in errors[0]
    assert not out.exists()
    fits = int(errors[0].rsplit("--max-size ", 1)[1].split()[0])
    ok = run_cmd(*cmd, "--max-size", str(fits), env=env)
    assert "4 views in" in ok.stderr
