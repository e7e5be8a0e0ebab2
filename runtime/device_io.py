"""Inputs and cached features kept on the execution device between graph calls.

On a GPU, a reference view's N images and the features of images seen before
would otherwise cross PCIe on every call (at 1600x1184 with N=7, 160 MB of
images in and 106 MB of features out and back). Here each image is uploaded
once and each feature map stays where the graph wrote it; a graph call's inputs
are gathered from them on the device by onnxruntime itself (I/O binding, see
:class:`DeviceBank`). With the CPU provider the same code runs on CPU OrtValues
(the test of this path); plain CPU runs do not use it.

The runtime has no ``onnx`` package, so the two-op gather graph is written in
protobuf wire format directly (field numbers of ``onnx.proto``, as
:mod:`pvamvs.core.onnx_file` reads them).
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Sequence

import numpy as np

# onnx.proto field numbers
_MODEL_IR, _MODEL_OPSET, _MODEL_GRAPH = 1, 8, 7
_OPSET_VERSION = 2
_GRAPH_NODE, _GRAPH_NAME, _GRAPH_INPUT, _GRAPH_OUTPUT = 1, 2, 11, 12
_NODE_INPUT, _NODE_OUTPUT, _NODE_OP, _NODE_ATTR = 1, 2, 4, 5
_ATTR_NAME, _ATTR_I, _ATTR_TYPE = 1, 3, 20
_ATTR_INT = 2
_VALUE_NAME, _VALUE_TYPE, _TYPE_TENSOR, _TENSOR_ELEM, _TENSOR_SHAPE = 1, 2, 1, 1, 2
_SHAPE_DIM, _DIM_PARAM = 1, 2
RANK = 5  # [1, N, C, H, W]: images and features alike
FLOAT, INT64 = 1, 7


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _int(field: int, value: int) -> bytes:
    return _varint(field << 3) + _varint(value)


def _msg(field: int, payload: bytes | str) -> bytes:
    data = payload.encode() if isinstance(payload, str) else payload
    return _varint(field << 3 | 2) + _varint(len(data)) + data


def _value(name: str, elem: int, rank: int) -> bytes:
    shape = b"".join(_msg(_SHAPE_DIM, _msg(_DIM_PARAM, f"{name}_{i}")) for i in range(rank))
    return _msg(_VALUE_NAME, name) + _msg(_VALUE_TYPE, _msg(_TYPE_TENSOR, _int(_TENSOR_ELEM, elem) + _msg(_TENSOR_SHAPE, shape)))


def _node(op: str, inputs: list[str], outputs: list[str], axis: int) -> bytes:
    attr = _msg(_ATTR_NAME, "axis") + _int(_ATTR_I, axis) + _int(_ATTR_TYPE, _ATTR_INT)
    return b"".join(_msg(_NODE_INPUT, i) for i in inputs) + b"".join(_msg(_NODE_OUTPUT, o) for o in outputs) + \
        _msg(_NODE_OP, op) + _msg(_NODE_ATTR, attr)


def take_graph() -> bytes:
    """ONNX model: ``all = Concat(bank, new, axis=1)``; ``picked = all[:, pick]``,
    ``kept = all[:, keep]`` (Gather on axis 1). Float tensors [1, M, ...] and
    [1, K, ...]; ``pick`` and ``keep`` int64 [J] and [L]."""
    graph = (
        _msg(_GRAPH_NODE, _node("Concat", ["bank", "new"], ["all"], 1))
        + _msg(_GRAPH_NODE, _node("Gather", ["all", "pick"], ["picked"], 1))
        + _msg(_GRAPH_NODE, _node("Gather", ["all", "keep"], ["kept"], 1))
        + _msg(_GRAPH_NAME, "pva_take")
        + b"".join(_msg(_GRAPH_INPUT, _value(n, t, r)) for n, t, r in (("bank", FLOAT, RANK), ("new", FLOAT, RANK), ("pick", INT64, 1), ("keep", INT64, 1)))
        + b"".join(_msg(_GRAPH_OUTPUT, _value(n, FLOAT, RANK)) for n in ("picked", "kept"))
    )
    return _int(_MODEL_IR, 8) + _msg(_MODEL_OPSET, _int(_OPSET_VERSION, 17)) + _msg(_MODEL_GRAPH, graph)


class DeviceBank:
    """Up to ``capacity`` tensors of one shape, kept by key on ``device`` as one
    [1, M, ...] OrtValue, least recently used dropped first. Not thread-safe:
    the caller holds a lock around :meth:`take` (it is a few device copies)."""

    def __init__(self, ort: Any, session: Any, device: str, capacity: int):
        self.ort = ort
        self.session = session  # an InferenceSession on take_graph(), on the model's provider
        self.device = device
        self.capacity = capacity
        self.rows: OrderedDict[bytes, int] = OrderedDict()  # key -> row of self.bank
        self.bank: Any = None

    def __contains__(self, key: bytes) -> bool:
        return key in self.rows

    def take(self, keys: list[bytes], new: Any = None, add: Sequence[tuple[bytes, int]] = (), want: bool = True) -> Any:
        """Rows ``keys`` as one [1, len(keys), ...] OrtValue on the device (None
        when ``want`` is False); then the bank also holds ``new``'s rows given by
        ``add`` as (key, row of ``new``). Keys must be in the bank or in ``add``."""
        m = len(self.rows)
        if new is None:
            if self.bank is None:
                raise KeyError("empty device bank")
            new = self._empty(self.bank.shape())
        if self.bank is None:
            self.bank = self._empty(new.shape())
        where = dict(self.rows)
        for key, row in add:
            where[key] = m + row
        pick = np.array([where[k] for k in keys] if want else [], dtype=np.int64)
        for k in keys:  # recently used: kept longest
            if k in self.rows:
                self.rows.move_to_end(k)
        added = dict(add)
        order = [k for k in self.rows if k not in added] + list(added)
        order = order[max(0, len(order) - self.capacity):]
        keep = np.array([where[k] for k in order], dtype=np.int64)
        binding = self.session.io_binding()
        binding.bind_ortvalue_input("bank", self.bank)
        binding.bind_ortvalue_input("new", new)
        binding.bind_cpu_input("pick", pick)
        binding.bind_cpu_input("keep", keep)
        binding.bind_output("picked", self.device, 0)
        binding.bind_output("kept", self.device, 0)
        self.session.run_with_iobinding(binding)
        picked, self.bank = binding.get_outputs()
        self.rows = OrderedDict((k, i) for i, k in enumerate(order))
        return picked if want else None

    def _empty(self, shape: list[int]) -> Any:
        return self.ort.OrtValue.ortvalue_from_numpy(np.zeros((1, 0, *shape[2:]), np.float32), self.device, 0)

    def clear(self) -> None:
        self.rows.clear()
        self.bank = None
