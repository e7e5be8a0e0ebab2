"""What an ONNX file holds, read before onnxruntime touches it.

A model file may come from anywhere, so it is checked with nothing but its bytes:
it must be an ONNX protobuf (not a zip, a pickle or random bytes), use only the
standard operator domains, and keep any external tensor data in files inside its
own folder (onnxruntime would otherwise read whatever path an entry names).

The protobuf wire format is read directly (the runtime does not depend on the
``onnx`` package). Field numbers are those of ``onnx.proto``.
"""
from __future__ import annotations

import mmap
import os
from dataclasses import dataclass, field
from typing import Any, Iterator

from pvamvs.core.errors import InputError

STANDARD_DOMAINS = ("", "ai.onnx")

# ModelProto
_M_OPSET, _M_GRAPH, _M_FUNCTIONS, _M_METADATA = 8, 7, 25, 14
# OperatorSetIdProto / StringStringEntryProto
_OPSET_DOMAIN, _KEY, _VALUE = 1, 1, 2
# GraphProto
_G_NODE, _G_INITIALIZER, _G_SPARSE_INITIALIZER = 1, 5, 15
# NodeProto / AttributeProto
_N_ATTRIBUTE, _N_DOMAIN = 5, 7
_A_T, _A_G, _A_TENSORS, _A_GRAPHS, _A_SPARSE, _A_SPARSES = 5, 6, 10, 11, 22, 23
# TensorProto / SparseTensorProto
_T_EXTERNAL, _T_LOCATION = 13, 14
_S_VALUES, _S_INDICES = 1, 2
# FunctionProto
_F_NODE, _F_OPSET, _F_DOMAIN = 7, 9, 10

_MAX_DEPTH = 64  # nested subgraphs; a deeper file is refused rather than recursed into


class _Malformed(Exception):
    pass


def _varint(buf, pos: int, end: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= end or shift > 63:
            raise _Malformed("truncated or over-long varint")
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, pos
        shift += 7


def _fields(buf, start: int, end: int) -> Iterator[tuple[int, int, Any]]:
    """(field number, wire type, value or (offset, end) for length-delimited) of one message."""
    pos = start
    while pos < end:
        tag, pos = _varint(buf, pos, end)
        num, wire = tag >> 3, tag & 7
        if num == 0:
            raise _Malformed("field number 0")
        if wire == 0:
            value, pos = _varint(buf, pos, end)
            yield num, wire, value
        elif wire == 2:
            length, pos = _varint(buf, pos, end)
            if pos + length > end:
                raise _Malformed("a field runs past the end of its message")
            yield num, wire, (pos, pos + length)
            pos += length
        elif wire == 1:
            pos += 8
            yield num, wire, None
        elif wire == 5:
            pos += 4
            yield num, wire, None
        else:
            raise _Malformed(f"wire type {wire}")
    if pos != end:
        raise _Malformed("a field runs past the end of its message")


def _text(buf, span) -> str:
    try:
        return bytes(buf[span[0]:span[1]]).decode("utf-8")
    except UnicodeDecodeError:
        raise _Malformed("a string is not UTF-8") from None


@dataclass
class OnnxFileReport:
    """What :func:`inspect_onnx_file` found."""

    domains: set[str] = field(default_factory=set)
    external_locations: list[str] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)  # metadata_props (pva.*)


class _Walker:
    def __init__(self, buf, deep: bool):
        self.buf = buf
        self.deep = deep  # walk every tensor for external data (only when the file names any)
        self.report = OnnxFileReport()

    def model(self, start: int, end: int) -> None:
        for num, wire, v in _fields(self.buf, start, end):
            if wire != 2:
                continue
            if num == _M_OPSET:
                self.opset(*v)
            elif num == _M_GRAPH and self.deep:
                self.graph(v[0], v[1], depth=0)
            elif num == _M_FUNCTIONS:
                self.function(*v)
            elif num == _M_METADATA:
                self.metadata(*v)

    def metadata(self, start: int, end: int) -> None:
        key = value = ""
        for num, wire, v in _fields(self.buf, start, end):
            if wire == 2 and num == _KEY:
                key = _text(self.buf, v)
            elif wire == 2 and num == _VALUE:
                value = _text(self.buf, v)
        self.report.metadata[key] = value

    def opset(self, start: int, end: int) -> None:
        domain = ""
        for num, wire, v in _fields(self.buf, start, end):
            if num == _OPSET_DOMAIN and wire == 2:
                domain = _text(self.buf, v)
        self.report.domains.add(domain)

    def function(self, start: int, end: int) -> None:
        for num, wire, v in _fields(self.buf, start, end):
            if wire != 2:
                continue
            if num == _F_OPSET:
                self.opset(*v)
            elif num == _F_DOMAIN:
                self.report.domains.add(_text(self.buf, v))
            elif num == _F_NODE and self.deep:
                self.node(v[0], v[1], depth=1)

    def graph(self, start: int, end: int, depth: int) -> None:
        if depth > _MAX_DEPTH:
            raise _Malformed(f"subgraphs nested deeper than {_MAX_DEPTH}")
        for num, wire, v in _fields(self.buf, start, end):
            if wire != 2:
                continue
            if num == _G_NODE:
                self.node(v[0], v[1], depth=depth)
            elif num == _G_INITIALIZER:
                self.tensor(*v)
            elif num == _G_SPARSE_INITIALIZER:
                self.sparse(*v)

    def node(self, start: int, end: int, depth: int) -> None:
        for num, wire, v in _fields(self.buf, start, end):
            if wire != 2:
                continue
            if num == _N_DOMAIN:
                self.report.domains.add(_text(self.buf, v))
            elif num == _N_ATTRIBUTE:
                for anum, awire, av in _fields(self.buf, *v):
                    if awire != 2:
                        continue
                    if anum in (_A_T, _A_TENSORS):
                        self.tensor(*av)
                    elif anum in (_A_G, _A_GRAPHS):
                        self.graph(av[0], av[1], depth=depth + 1)
                    elif anum in (_A_SPARSE, _A_SPARSES):
                        self.sparse(*av)

    def sparse(self, start: int, end: int) -> None:
        for num, wire, v in _fields(self.buf, start, end):
            if wire == 2 and num in (_S_VALUES, _S_INDICES):
                self.tensor(*v)

    def tensor(self, start: int, end: int) -> None:
        for num, wire, v in _fields(self.buf, start, end):
            if num == _T_EXTERNAL and wire == 2:
                key = value = None
                for enum, ewire, ev in _fields(self.buf, *v):
                    if ewire == 2 and enum == _KEY:
                        key = _text(self.buf, ev)
                    elif ewire == 2 and enum == _VALUE:
                        value = _text(self.buf, ev)
                if key == "location":
                    self.report.external_locations.append(value or "")


def _kind_of_non_onnx(head: bytes) -> str | None:
    if not head:
        return "empty file"
    if head.startswith(b"PK\x03\x04"):
        return "a zip archive (a PyTorch checkpoint? turn it into a model with pva-export)"
    if head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05"):
        return "a Python pickle (a PyTorch checkpoint? turn it into a model with pva-export)"
    return None


def inspect_onnx_file(path: str | os.PathLike) -> OnnxFileReport:
    """Check ``path`` as an ONNX model file; InputError names the problem.

    Refused: files that are not an ONNX protobuf, operator domains other than
    the standard ones, external data outside the model's folder.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            head = f.read(8)
            kind = _kind_of_non_onnx(head)
            if kind:
                raise InputError(path, f"not an ONNX model: {kind}")
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    except OSError as e:
        raise InputError(path, f"cannot read model ({e.strerror or e})") from None
    try:
        # An external-data entry needs a "location" key: without those bytes the
        # file names no external file, and the tensors need no walk.
        deep = buf.find(b"\n\x08location") >= 0
        walker = _Walker(buf, deep)
        try:
            walker.model(0, size)
        except _Malformed as e:
            raise InputError(path, f"not an ONNX model (malformed protobuf: {e})") from None
        except RecursionError:
            raise InputError(path, "not an ONNX model (nested too deeply)") from None
    finally:
        buf.close()
    report = walker.report
    odd = sorted(report.domains - set(STANDARD_DOMAINS))
    if odd:
        raise InputError(path, f"custom operator domain {odd[0]!r} refused (a pvamvsnet model uses standard ONNX operators only)")
    folder = os.path.realpath(os.path.dirname(os.path.abspath(path)))
    for loc in report.external_locations:
        _check_location(path, folder, loc)
    return report


def _check_location(path: str, folder: str, loc: str) -> None:
    if "\0" in loc:
        raise InputError(path, f"external data location {loc[:80]!r} is not a file name; refused")
    if not loc or os.path.isabs(loc) or loc.startswith(("/", "\\")) or ":" in loc or ".." in loc.replace("\\", "/").split("/"):
        raise InputError(path, f"external data location {loc[:80]!r} is outside the model's folder; refused")
    target = os.path.realpath(os.path.join(folder, loc))
    if os.path.commonpath([folder, target]) != folder:
        raise InputError(path, f"external data location {loc[:80]!r} leads outside the model's folder (a link); refused")
