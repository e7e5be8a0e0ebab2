"""A long-lived DepthModel inside someone else's process: several threads at once,
many calls on rotating scenes (memory stays flat), scenes released free their images."""
from __future__ import annotations

import gc
import threading
import time
import weakref
from collections import OrderedDict

import numpy as np
import pytest
from scene_factory import write_scene

from pvamvs.core.camera import Camera
from pvamvs.pipeline import infer as pipeline_infer
from pvamvs.pipeline.infer import InferOptions, infer_scene
from pvamvs.pipeline.reconstruction import ReconstructOptions, reconstruct
from pvamvs.runtime.bundled import bundled_model_path
from pvamvs.runtime.onnx_model import DepthModel
from pvamvs.runtime.scene_loader import load_scene

SIZE = 32


@pytest.fixture(scope="module")
def model():
    return DepthModel(bundled_model_path(), threads=1)


def inputs(seed: int, n: int = 5, size: int = SIZE):
    """One reference view's arguments for ``infer``: n random images (distinct per seed)."""
    rng = np.random.default_rng(seed)
    images = [rng.random((size, size, 3), dtype=np.float32) for _ in range(n)]
    K = np.array([[0.9 * size, 0, size / 2], [0, 0.9 * size, size / 2], [0, 0, 1.0]])
    cams = []
    for i in range(n):
        E = np.eye(4)
        E[0, 3] = -0.05 * i + 0.001 * (seed % 7)
        cams.append(Camera(K, E, 1.0, 0.01, 192))
    return images, cams, np.linspace(1.0, 2.0 + 0.01 * (seed % 5), 192, dtype=np.float32)


def rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def test_threads_give_the_single_thread_results(model):
    calls = {t: [100 * t + i for i in range(3)] for t in range(4)}
    single = DepthModel(bundled_model_path(), threads=1)
    expected = {s: single.infer(*inputs(s)) for ss in calls.values() for s in ss}
    got: dict[int, object] = {}
    errors: list[BaseException] = []
    start = threading.Barrier(4)

    def work(seeds):
        try:
            start.wait()
            for s in seeds:
                got[s] = model.infer(*inputs(s))
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(ss,)) for ss in calls.values()]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for s, e in expected.items():
        assert got[s].depth.tobytes() == e.depth.tobytes(), s
        assert got[s].confidence.tobytes() == e.confidence.tobytes(), s


def test_threads_sharing_images_agree_with_one_thread(model):
    """Threads whose references share source images (the feature cache serves
    some of them): the same results as uncached calls to float rounding, and
    no lost or corrupted cache entries."""
    shared = inputs(7, n=8)
    def call(i):
        idx = [i % 8] + [(i + k) % 8 for k in (1, 2, 3, 4)]
        return [shared[0][j] for j in idx], [shared[1][j] for j in idx], shared[2]
    plain = DepthModel(bundled_model_path(), threads=1, feature_cache=0)
    expected = [plain.infer(*call(i)) for i in range(8)]
    model.clear_feature_cache()
    got: dict[int, object] = {}
    errors: list[BaseException] = []

    def work(ids):
        try:
            for i in ids:
                got[i] = model.infer(*call(i))
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=work, args=(list(range(t, 8, 4)) * 2,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for i, e in enumerate(expected):
        np.testing.assert_allclose(got[i].depth, e.depth, rtol=1e-5)
        np.testing.assert_allclose(got[i].confidence, e.confidence, atol=1e-5)
    assert model.feature_stats["reused"] > 0


class SlowDict(OrderedDict):
    """A feature cache whose membership test yields the interpreter, widening the
    window between looking an entry up and reading it (where another thread may evict)."""

    def __contains__(self, key):
        time.sleep(0.005)
        return super().__contains__(key)


def test_the_feature_cache_under_contention():
    """A 2-entry cache, 4 threads whose references share images: entries are
    evicted while others look them up. Without the lock this raised KeyError."""
    model = DepthModel(bundled_model_path(), threads=1, feature_cache=2)
    model._features = SlowDict()
    shared = inputs(11, n=6)

    def call(i):
        idx = [i % 6] + [(i + k) % 6 for k in (1, 2, 3, 4)]
        return [shared[0][j] for j in idx], [shared[1][j] for j in idx], shared[2]

    plain = DepthModel(bundled_model_path(), threads=1, feature_cache=0)
    expected = [plain.infer(*call(i)) for i in range(6)]
    errors: list[BaseException] = []
    got: dict[tuple[int, int], object] = {}

    def work(t):
        try:
            for r in range(6):
                i = (t + r) % 6
                got[t, r] = (i, model.infer(*call(i)))
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for i, res in got.values():
        np.testing.assert_allclose(res.depth, expected[i].depth, rtol=1e-5)
    assert len(model._features) <= 2


def test_memory_stays_flat_over_many_calls_on_rotating_scenes(model):
    """200 calls (the bench, bench/bench_soak.py, runs 1,000) on 10 rotating
    7-view scenes, each reference with the next 4 views as sources (features are
    reused within a scene, evicted for the next): after 50 calls of warm-up the
    process grows < 5%."""
    scenes = [inputs(1000 + k, n=7) for k in range(10)]

    def call(i):
        images, cams, hyp = scenes[(i // 7) % 10]
        ids = [(i + k) % 7 for k in range(5)]
        return [images[j] for j in ids], [cams[j] for j in ids], hyp

    model.clear_feature_cache()
    for i in range(50):
        model.infer(*call(i))
    gc.collect()
    warm = rss_bytes()
    for i in range(50, 200):
        model.infer(*call(i))
    gc.collect()
    grown = rss_bytes() - warm
    assert grown < 0.05 * warm, f"RSS grew {grown / 2**20:.1f} MiB over {warm / 2**20:.0f} MiB"
    assert len(model._features) <= model.feature_cache_size
    assert model.feature_stats["reused"] > 0


def test_the_feature_cache_is_bounded(model):
    model.clear_feature_cache()
    for s in range(12):  # 60 distinct images through a 32-entry cache
        model.infer(*inputs(2000 + s))
    assert len(model._features) == model.feature_cache_size
    model.clear_feature_cache()
    assert len(model._features) == 0


def test_a_released_scene_frees_its_images(tmp_path, monkeypatch, model):
    """Neither the scene run nor the model keeps a scene or its decoded images
    alive once the caller drops them."""
    write_scene(tmp_path / "scene", n_views=4, size=(64, 64))
    made: list[weakref.ref] = []
    real = pipeline_infer.base_image

    def tracked(view, max_size=None):
        img, cam = real(view, max_size)
        made.append(weakref.ref(img))
        return img, cam

    monkeypatch.setattr(pipeline_infer, "base_image", tracked)
    scene = load_scene(tmp_path / "scene")
    scene_ref = weakref.ref(scene)
    result = infer_scene(model, scene, tmp_path / "out", InferOptions(levels=2, previews=True))
    assert len(made) == 4 and len(result.maps[0]) == 4
    del scene, result
    gc.collect()
    assert scene_ref() is None, "something keeps the scene alive"
    assert all(r() is None for r in made), "decoded images outlive their scene"


def test_a_released_reconstruction_frees_its_scene(tmp_path, model):
    write_scene(tmp_path / "scene", n_views=3, size=(64, 64))
    scene = load_scene(tmp_path / "scene")
    scene_ref = weakref.ref(scene)
    rec = reconstruct(model, scene, tmp_path / "out", ReconstructOptions(infer=InferOptions(levels=1), threads=1))
    assert rec.points is not None
    del scene, rec
    gc.collect()
    assert scene_ref() is None
