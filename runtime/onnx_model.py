"""Load an exported model once and run it on NumPy arrays (no torch)."""
from __future__ import annotations

import hashlib
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np
import onnxruntime as ort

from pvamvs.core.camera import Camera, relative_projection
from pvamvs.core.digest import file_sha256
from pvamvs.core.errors import InputError
from pvamvs.core.onnx_contract import (
    CACHED_FEATURES,
    FEATURE_CACHE_FORMAT,
    FEATURE_GIVEN,
    FEATURE_STRIDE,
    FEATURES,
    INPUTS,
    OUTPUTS,
    SIZE_MULTIPLE,
    ModelInfo,
    check_graph_shapes,
)
from pvamvs.core.onnx_file import inspect_onnx_file
from pvamvs.runtime.device_io import DeviceBank, take_graph
from pvamvs.runtime.graph_choice import choose_graph
from pvamvs.runtime.providers import CUDA, choose_providers, is_gpu, provider_names, session_providers
from pvamvs.runtime.session_cache import create_session, default_cache_dir

USE_DEFAULT: Any = object()  # cache_dir not given: the user cache folder (runtime.session_cache)


@dataclass
class DepthResult:
    depth: np.ndarray  # [H/4, W/4] float32
    confidence: np.ndarray  # [H/4, W/4] float32
    camera: Camera  # the reference camera at the depth map's resolution


class DepthModel:
    """An exported pvamvsnet ONNX model.

    >>> model = DepthModel("model.onnx")
    >>> result = model.infer(images, cameras, depth_values)   # one reference view

    With a format-2 model, :meth:`infer` keeps the features of the last
    ``feature_cache`` images it saw (keyed by their pixel content) and feeds
    them back instead of recomputing them: over a scene, each image's features
    are computed once per level, not once per reference view using it. The
    results agree with uncached runs to float rounding (~1e-6: the cached
    values are the graph's own, computed in another batch).
    ``feature_cache=0`` turns this off.

    One model may serve several threads at once: onnxruntime's ``run`` is
    thread-safe and the feature cache is guarded by a lock held only while it is
    read or updated (never during a graph call). A thread's result does not
    depend on the others: its images' features come from the cache only when
    that very image was seen before, in any thread (the ~1e-6 difference above).
    :meth:`clear_feature_cache` drops the cached features (e.g. between scenes).

    ``graph``: which formulation to load (:mod:`pvamvs.runtime.graph_choice`):
    "auto" picks the provider's (the GPU providers take ``NAME.reference.onnx``
    when it lies beside ``NAME.onnx``); :attr:`graph`, :attr:`precision` and
    :meth:`describe` say what was loaded and why.

    ``io_binding`` (default: on for the GPU providers): graph inputs and cached
    features stay on the device between calls (:mod:`pvamvs.runtime.device_io`);
    each image is uploaded once and a graph call gathers its inputs there. The
    results are those of plain runs (the gathered tensors are exact copies).
    """

    def __init__(self, path: str | os.PathLike, provider: str = "auto", threads: int = 0, feature_cache: int = 32, cache_dir: str | None = USE_DEFAULT,
                 graph: str = "auto", io_binding: bool | None = None):
        t0 = time.perf_counter()
        self.requested_path = os.fspath(path)
        if not os.path.isfile(self.requested_path):
            raise InputError(self.requested_path, "no such model file")
        inspect_onnx_file(self.requested_path)  # before onnxruntime reads anything the file points to
        providers = choose_providers(provider)
        choice = choose_graph(self.requested_path, providers[0], graph)
        self.path, self.graph, self.precision, self.graph_note = choice.path, choice.graph, choice.precision, choice.note
        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = int(threads)
        # The memory-pattern planner doubles peak memory for these volumes.
        opts.enable_mem_pattern = False
        opts.log_severity_level = 3
        try:
            self.sha256 = file_sha256(self.path)
            cache = default_cache_dir() if cache_dir is USE_DEFAULT else cache_dir
            self.session, self.graph_source = create_session(ort, self.path, self.sha256, opts, session_providers(providers, cache), cache)
        except InputError:
            raise
        except Exception as e:
            msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise InputError(self.path, f"not a loadable ONNX model ({msg[:160]})") from None
        meta = self.session.get_modelmeta().custom_metadata_map
        try:
            self.info = ModelInfo.from_metadata(meta)
        except ValueError as e:
            raise InputError(self.path, str(e)) from None
        names_in = [i.name for i in self.session.get_inputs()]
        names_out = [o.name for o in self.session.get_outputs()]
        if names_in[: len(INPUTS)] != list(INPUTS) or not set(OUTPUTS) <= set(names_out):
            raise InputError(self.path, f"unexpected graph signature: inputs {names_in}, outputs {names_out}")
        try:
            check_graph_shapes(self.info, {i.name: i.shape for i in self.session.get_inputs()})
        except ValueError as e:
            raise InputError(self.path, str(e)) from None
        self.provider = self.session.get_providers()[0]
        optional = {i.name for i in self.session.get_overridable_initializers()}
        self.caches_features = (
            self.info.format >= FEATURE_CACHE_FORMAT and feature_cache > 0
            and {CACHED_FEATURES, FEATURE_GIVEN} <= optional | set(names_in) and FEATURES in names_out
        )
        self.feature_cache_size = feature_cache
        self._features: OrderedDict[bytes, np.ndarray] = OrderedDict()
        self._features_lock = threading.Lock()
        self.feature_stats = {"computed": 0, "reused": 0}
        self.on_gpu = is_gpu(self.provider)
        self.io_binding = self.on_gpu if io_binding is None else bool(io_binding)
        self._banks: dict[tuple, DeviceBank] = {}
        if self.io_binding:
            self.device = "cuda" if self.on_gpu else "cpu"
            # the gather graph runs where the model's tensors are: CUDA (also under TensorRT) or CPU
            take_providers = [CUDA] if self.on_gpu else provider_names(self.session.get_providers())[-1:]
            self._take = ort.InferenceSession(take_graph(), _quiet_options(), providers=take_providers)
        self.load_seconds = time.perf_counter() - t0

    def describe(self) -> str:
        """One line for the user: what the model is and how it was loaded."""
        depths = ",".join(map(str, self.info.depths))
        kept = "images and features" if self.caches_features else "images"
        bound = f", {kept} kept on the device" if self.io_binding else ""
        return (f"{self.path}: {self.info.arch}, N={self.views}, D={depths}, {self.precision}; provider {self.provider}{bound}, "
                f"graph {self.graph_note}, loaded in {self.load_seconds:.1f} s ({self.graph_source})")

    def graph_record(self) -> dict:
        """What the run summary records of the loaded graph."""
        return {"file": self.path, "formulation": self.graph, "precision": self.precision, "why": self.graph_note,
                "io_binding": self.io_binding}

    @property
    def views(self) -> int:
        return self.info.views

    def run(self, images: np.ndarray, src_rot: np.ndarray, src_trans: np.ndarray, depth_values: np.ndarray):
        """Raw graph call on batched arrays (see :mod:`pvamvs.runtime.model_io`)."""
        feeds = {
            "images": np.ascontiguousarray(images, dtype=np.float32),
            "src_rot": np.ascontiguousarray(src_rot, dtype=np.float32),
            "src_trans": np.ascontiguousarray(src_trans, dtype=np.float32),
            "depth_values": np.ascontiguousarray(depth_values, dtype=np.float32),
        }
        depth, conf = self.session.run(list(OUTPUTS), feeds)
        return depth, conf

    def clear_feature_cache(self) -> None:
        """Forget every cached feature map (memory back; results unchanged)."""
        with self._features_lock:
            self._features.clear()
            self._banks.clear()

    def _bank(self, kind: str, shape: tuple) -> DeviceBank:
        """The device bank of ``kind`` ("images" or "features") for tensors of ``shape`` (caller holds the lock)."""
        key = (kind, shape)
        if key not in self._banks:
            self._banks[key] = DeviceBank(ort, self._take, self.device, max(self.feature_cache_size, self.views))
        return self._banks[key]

    def _run_bound(self, rot: np.ndarray, trans: np.ndarray, depth_values: np.ndarray, images: list[np.ndarray]):
        """:meth:`run` / :meth:`_run_cached` with the images and features on the device."""
        keys = [_image_key(im) for im in images]
        h, w = images[0].shape[:2]
        binding = self.session.io_binding()
        with self._features_lock:
            bank = self._bank("images", (h, w))
            new = list(dict.fromkeys(k for k in keys if k not in bank))
            upload = None
            if new:
                first = {k: im for k, im in zip(reversed(keys), reversed(images))}
                stack = np.stack([first[k].transpose(2, 0, 1) for k in new])[None].astype(np.float32)
                upload = ort.OrtValue.ortvalue_from_numpy(np.ascontiguousarray(stack), self.device, 0)
            binding.bind_ortvalue_input("images", bank.take(keys, upload, [(k, i) for i, k in enumerate(new)]))
            given = np.zeros(len(keys), bool)
            if self.caches_features:
                feats = self._bank("features", (h // FEATURE_STRIDE, w // FEATURE_STRIDE))
                given = np.array([k in feats for k in keys])
                if given.any():
                    known = next(k for k in keys if k in feats)
                    binding.bind_ortvalue_input(CACHED_FEATURES, feats.take([k if k in feats else known for k in keys]))
                    binding.bind_ortvalue_input(FEATURE_GIVEN, ort.OrtValue.ortvalue_from_numpy(given))
        for name, value in (("src_rot", rot), ("src_trans", trans), ("depth_values", depth_values)):
            binding.bind_cpu_input(name, np.ascontiguousarray(value, dtype=np.float32))
        binding.bind_output("depth", "cpu")
        binding.bind_output("confidence", "cpu")
        if self.caches_features:
            binding.bind_output(FEATURES, self.device, 0)
        self.session.run_with_iobinding(binding)
        outs = binding.get_outputs()
        depth, conf = outs[0].numpy(), outs[1].numpy()
        if self.caches_features:
            with self._features_lock:
                feats = self._bank("features", (h // FEATURE_STRIDE, w // FEATURE_STRIDE))
                add = list({k: i for i, (k, g) in reversed(list(enumerate(zip(keys, given)))) if not g and k not in feats}.items())
                feats.take([], outs[2], add, want=False)
                self.feature_stats["reused"] += int(given.sum())
                self.feature_stats["computed"] += int((~given).sum())
        return depth, conf

    def _run_cached(self, batch: np.ndarray, rot: np.ndarray, trans: np.ndarray, depth_values: np.ndarray, images: list[np.ndarray]):
        """:meth:`run` for one reference, feeding back the features of images seen before."""
        keys = [_image_key(im) for im in images]
        feeds = {
            "images": np.ascontiguousarray(batch, dtype=np.float32),
            "src_rot": np.ascontiguousarray(rot, dtype=np.float32),
            "src_trans": np.ascontiguousarray(trans, dtype=np.float32),
            "depth_values": np.ascontiguousarray(depth_values, dtype=np.float32),
        }
        h, w = batch.shape[-2] // FEATURE_STRIDE, batch.shape[-1] // FEATURE_STRIDE
        with self._features_lock:  # lookup and copy out together: another thread may evict
            found = {k: self._features[k] for k in keys if k in self._features and self._features[k].shape[-2:] == (h, w)}
            for k in found:
                self._features.move_to_end(k)
        given = np.array([k in found for k in keys])
        if given.any():
            shape = next(iter(found.values())).shape
            cached = np.zeros((1, len(keys), *shape), dtype=np.float32)
            for i, k in enumerate(keys):
                if k in found:
                    cached[0, i] = found[k]
            feeds[CACHED_FEATURES] = cached
            feeds[FEATURE_GIVEN] = given
        depth, conf, feats = self.session.run([*OUTPUTS, FEATURES], feeds)
        with self._features_lock:
            for i, (k, g) in enumerate(zip(keys, given)):
                if not g:
                    self._features[k] = feats[0, i].copy()
                    self._features.move_to_end(k)
            while len(self._features) > self.feature_cache_size:
                self._features.popitem(last=False)
            self.feature_stats["reused"] += int(given.sum())
            self.feature_stats["computed"] += int((~given).sum())
        return depth, conf

    def infer(self, images: list[np.ndarray], cameras: list[Camera], depth_values: np.ndarray) -> DepthResult:
        """Depth of ``images[0]`` from it and its sources.

        images: N arrays [H,W,3] float32 RGB in [0,1], all the same size, H and W
        multiples of 32; cameras: their cameras at that image size;
        depth_values: [D] hypotheses, D one of the model's ``pva.depths``.
        """
        n = self.info.views
        if len(images) != n or len(cameras) != n:
            raise ValueError(f"the model takes {n} views, got {len(images)} images and {len(cameras)} cameras")
        h, w = images[0].shape[:2]
        if h % SIZE_MULTIPLE or w % SIZE_MULTIPLE:
            raise ValueError(f"image size {w}x{h} is not a multiple of {SIZE_MULTIPLE}")
        if any(im.shape[:2] != (h, w) for im in images):
            raise ValueError("all views of one reference must have the same size")
        if len(depth_values) not in self.info.depths:
            raise ValueError(f"the model takes D in {self.info.depths}, got {len(depth_values)}")
        feat_cams = [c.scaled(1.0 / FEATURE_STRIDE) for c in cameras]
        rel = [relative_projection(feat_cams[0], c) for c in feat_cams[1:]]
        geometry = (
            np.stack([r for r, _ in rel])[None],
            np.stack([t for _, t in rel])[None],
            np.asarray(depth_values, dtype=np.float32)[None],
        )
        if self.io_binding:
            depth, conf = self._run_bound(*geometry, images)
        else:
            args = (np.stack([im.transpose(2, 0, 1) for im in images])[None], *geometry)
            depth, conf = self._run_cached(*args, images) if self.caches_features else self.run(*args)
        return DepthResult(depth[0], conf[0], feat_cams[0])


def _quiet_options() -> Any:
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    return opts


def _image_key(image: np.ndarray) -> bytes:
    """Identity of an image by content (shape, dtype and pixels)."""
    a = np.ascontiguousarray(image)
    h = hashlib.blake2b(digest_size=16)
    h.update(repr((a.shape, a.dtype.str)).encode())
    h.update(a.view(np.uint8).data if a.size else b"")
    return h.digest()

