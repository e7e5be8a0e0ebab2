"""Convolution blocks shared by the feature nets and cost regularisers.

Attribute names (``conv``, ``gn``, ``bn``) follow the public PVA-MVSNet and
MVSNet_pytorch code so that their checkpoints load without key renaming.
"""
from __future__ import annotations

import contextlib

import torch
import torch.nn as nn
import torch.nn.functional as F

# Which graph DepthNet traces: "reference" (the training formulation, one
# [B,C,D,H,W] volume) or "planes" (the inference formulation: depth-major
# tensors, 3D convs as 2D convs, the cost volume built in depth chunks).
# Set by :func:`export_formulation`; an ONNX export without it gets "planes".
_FORMULATION: str | None = None
FORMULATIONS = ("reference", "planes")


@contextlib.contextmanager
def export_formulation(kind: str | None):
    """Trace (or run eagerly, for tests) with the given formulation."""
    global _FORMULATION
    if kind is not None and kind not in FORMULATIONS:
        raise ValueError(f"unknown formulation {kind!r} (choose from {', '.join(FORMULATIONS)})")
    old, _FORMULATION = _FORMULATION, kind
    try:
        yield
    finally:
        _FORMULATION = old


def active_formulation() -> str:
    """"planes" while exporting (unless told otherwise) or inside
    ``export_formulation("planes")``; "reference" otherwise (training, eager)."""
    if _FORMULATION is not None:
        return _FORMULATION
    return "planes" if torch.onnx.is_in_onnx_export() else "reference"


class _SumSquare(torch.autograd.Function):
    """``(x * x).sum(dim, keepdim)``, exported as one ReduceSumSquare (one pass, no x*x tensor)."""

    @staticmethod
    def forward(ctx, x, dim: int, keepdim: bool):
        return (x * x).sum(dim, keepdim=keepdim)

    @staticmethod
    def symbolic(g, x, dim: int, keepdim: bool):
        return g.op("ReduceSumSquare", x, axes_i=[dim], keepdims_i=int(keepdim))


def sum_square(x: torch.Tensor, dim: int, keepdim: bool = False) -> torch.Tensor:
    return _SumSquare.apply(x, dim, keepdim)


def groups_for(channels: int, group_channels: int = 8) -> int:
    """Number of GroupNorm groups used by the reference: one group per 8 channels."""
    return int(max(1, channels / group_channels))


class ExportableGroupNorm(nn.GroupNorm):
    """``nn.GroupNorm`` whose ONNX export stays accurate.

    The exporter's InstanceNormalization path is off by ~1e-4 and the opset-21
    GroupNormalization op by up to 0.13 on non-zero-mean input. During export we
    emit the normalisation as explicit two-pass reductions (mean first, then the
    variance of the centred values, each reduced over the innermost axis first),
    which matches torch to ~1e-6. Eager mode keeps torch's fused kernel.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (torch.onnx.is_in_onnx_export() or _FORMULATION == "planes"):
            return super().forward(x)
        shape = x.shape
        rows = shape[1] // self.num_groups
        for size in shape[2:-1]:
            rows = rows * size
        # No -1 in the shape: a batch of 0 images (format 2, every view cached) must reshape too.
        g = x.reshape(shape[0], self.num_groups, rows, shape[-1])
        mean = g.mean(dim=3, keepdim=True).mean(dim=2, keepdim=True)
        centred = g - mean
        # sum of squares over the innermost axis without a centred**2 tensor
        var = (sum_square(centred, 3, True) / shape[-1]).mean(dim=2, keepdim=True)
        inv = 1.0 / torch.sqrt(var + self.eps)  # [B, G, 1, 1]
        if not self.affine:
            return (centred * inv).reshape(shape)
        # per-channel scale folded with the group's 1/std: two passes over x, not three
        cg = shape[1] // self.num_groups
        scale = (inv.reshape(shape[0], self.num_groups, 1) * self.weight.view(1, self.num_groups, cg)).reshape(shape[0], shape[1], 1)
        spatial = rows // cg * shape[-1]
        y = centred.reshape(shape[0], shape[1], spatial) * scale + self.bias.view(1, -1, 1)
        return y.reshape(shape)


class ConvGnReLU(nn.Module):
    def __init__(self, cin: int, cout: int, kernel_size: int = 3, stride: int = 1, padding: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel_size, stride=stride, padding=padding, bias=False)
        self.gn = ExportableGroupNorm(groups_for(cout), cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.gn(self.conv(x)))


class DeconvGnReLU(nn.Module):
    """Stride-2 transposed convolution that exactly doubles H and W."""

    def __init__(self, cin: int, cout: int):
        super().__init__()
        self.conv = nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=1, output_padding=1, bias=False)
        self.gn = ExportableGroupNorm(groups_for(cout), cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.gn(self.conv(x)))


class ConvBnReLU(nn.Module):
    def __init__(self, cin: int, cout: int, kernel_size: int = 3, stride: int = 1, pad: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, kernel_size, stride=stride, padding=pad, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)))


class ConvGnReLU3D(nn.Module):
    def __init__(self, cin: int, cout: int, kernel_size: int = 3, stride: int = 1, pad: int = 1):
        super().__init__()
        self.conv = nn.Conv3d(cin, cout, kernel_size, stride=stride, padding=pad, bias=False)
        self.gn = ExportableGroupNorm(groups_for(cout), cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.gn(self.conv(x)))


class ConvBnReLU3D(nn.Module):
    def __init__(self, cin: int, cout: int, kernel_size: int = 3, stride: int = 1, pad: int = 1):
        super().__init__()
        self.conv = nn.Conv3d(cin, cout, kernel_size, stride=stride, padding=pad, bias=False)
        self.bn = nn.BatchNorm3d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)))


def deconv3d(cin: int, cout: int, norm: str) -> nn.Sequential:
    """Transposed 3D conv + norm + ReLU as an ``nn.Sequential`` (keys ``N.0``, ``N.1``)."""
    norm_layer = ExportableGroupNorm(groups_for(cout), cout) if norm == "gn" else nn.BatchNorm3d(cout)
    return nn.Sequential(
        nn.ConvTranspose3d(cin, cout, 3, stride=2, padding=1, output_padding=1, bias=False),
        norm_layer,
        nn.ReLU(inplace=True),
    )


# --- The "planes" formulation of the 3D layers -------------------------------
#
# A volume is held depth-major, [B, D, C, H, W], possibly as a list of
# consecutive depth chunks. A k=3 3D conv is then ONE 2D conv over the B*D
# planes whose output channels are the three depth taps' partial sums, added
# with a one-plane shift (neighbouring chunks exchange one plane). onnxruntime
# runs 2D convs through its blocked-layout (NCHWc) kernels, 2-2.5x faster than
# its 3D conv; the result equals the 3D conv up to float summation order.
# Eval mode only: BatchNorm uses its running statistics (folded into the conv).


def _taps(x: torch.Tensor, weight: torch.Tensor, taps: int, stride: int = 1, padding: int = 1, bias=None) -> torch.Tensor:
    """2D conv of every plane of depth-major x [B, Dk, C, H, W] -> [B, Dk, taps, Co, H', W']."""
    b, dk = x.shape[0], x.shape[1]
    y = F.conv2d(x.reshape(b * dk, x.shape[2], x.shape[3], x.shape[4]), weight, bias, stride=stride, padding=padding)
    return y.reshape(b, dk, taps, y.shape[1] // taps, y.shape[2], y.shape[3])


def _zero_plane(t: torch.Tensor) -> torch.Tensor:
    return torch.zeros_like(t[:, :1])


def plane_conv3d(chunks: list[torch.Tensor], weight: torch.Tensor, stride: int = 1, bias: torch.Tensor | None = None) -> list[torch.Tensor]:
    """``conv3d(x, weight, bias, stride, padding=1)`` (k=3) of the depth-major
    volume ``torch.cat(chunks, 1)``, returned as the matching output chunks.

    stride 1: out[d] = T0(x[d-1]) + T1(x[d]) + T2(x[d+1]) with Tk the 2D conv by
    weight[:, :, k]; all three from one conv with 3*Co output channels.
    stride 2: planes are paired, (x[2j], x[2j+1]) as 2*C channels, and one conv
    gives [T1 x[2j] + T2 x[2j+1], T0 x[2j+1]]: out[j] = first[j] + second[j-1].
    Chunks must then hold an even number of planes.
    """
    push = _stream_conv3d(weight, stride, bias)
    out = []
    for c in chunks:
        out += push(c)
    return out + push(None)


def _stream_conv3d(weight: torch.Tensor, stride: int, bias: torch.Tensor | None):
    """:func:`plane_conv3d` as a consumer of chunks that arrive one by one:
    returns ``push(chunk_or_None) -> list of finished output chunks`` (None
    ends the volume). An output chunk is formed as soon as its neighbour's
    taps exist, so at most two chunks' taps are alive at a time."""
    co = weight.shape[0]
    zb = torch.zeros(co, dtype=weight.dtype, device=weight.device)
    state = {"prev": None, "cur": None}
    if stride == 1:
        wcat = torch.cat([weight[:, :, 0], weight[:, :, 1], weight[:, :, 2]], 0)
        bcat = None if bias is None else torch.cat([zb, bias, zb])  # on the centre tap: once per output

        def push(c):
            prev, cur = state["prev"], state["cur"]
            y = None if c is None else _taps(c, wcat, 3, bias=bcat)
            out = []
            if cur is not None:  # finish the chunk before this one
                t0, t1, t2 = cur[:, :, 0], cur[:, :, 1], cur[:, :, 2]
                before = prev[:, -1:, 0] if prev is not None else _zero_plane(t0)
                after = y[:, :1, 2] if y is not None else _zero_plane(t2)
                out.append(t1 + torch.cat([before, t0[:, :-1]], 1) + torch.cat([t2[:, 1:], after], 1))
            state["prev"], state["cur"] = cur, y
            return out
        return push
    if stride != 2:
        raise ValueError("plane_conv3d supports strides 1 and 2")
    zero = torch.zeros_like(weight[:, :, 0])
    wpair = torch.cat([torch.cat([weight[:, :, 1], weight[:, :, 2]], 1), torch.cat([zero, weight[:, :, 0]], 1)], 0)
    bpair = None if bias is None else torch.cat([bias, zb])

    def push2(c):
        if c is None:
            return []
        b, dk, ci, h, w = c.shape
        y = _taps(c.reshape(b, dk // 2, 2 * ci, h, w), wpair, 2, stride=2, bias=bpair)
        first, second = y[:, :, 0], y[:, :, 1]
        before = state["cur"][:, -1:, 1] if state["cur"] is not None else _zero_plane(second)
        state["cur"] = y
        return [first + torch.cat([before, second[:, :-1]], 1)]
    return push2


def _block_conv(block: nn.Module, gain: float):
    """(weight, stride, bias, norm) of a ConvGnReLU3D / ConvBnReLU3D with the
    gain folded into the weight and an eval BatchNorm folded into weight and bias."""
    conv = block.conv
    if conv.kernel_size != (3, 3, 3) or conv.padding != (1, 1, 1) or conv.bias is not None:
        raise ValueError("plane_block expects k=3, padding=1 convs without bias")
    norm = block.gn if hasattr(block, "gn") else block.bn
    weight = conv.weight if gain == 1.0 else conv.weight * gain
    if isinstance(norm, nn.GroupNorm):
        return weight, conv.stride[0], None, norm
    scale, shift = bn_affine(norm)
    return weight * scale.view(-1, 1, 1, 1, 1), conv.stride[0], shift, None


class ChunkOrder:
    """Makes each chunk of a traced graph depend on the previous chunk's
    finished outputs, so that onnxruntime (whose execution order is a
    depth-first walk back from the outputs) builds, consumes and frees the
    chunks one after another instead of building them all first. The tie is
    ``+ 0 * (one element)`` on a tiny tensor (the chunk's depth values):
    exact, and a no-op outside tracing."""

    def __init__(self):
        self.token = None

    def done(self, tensors: list[torch.Tensor]) -> None:
        if not torch.jit.is_tracing():
            return
        for t in tensors:
            one = t.reshape(-1)[:1] * 0.0
            self.token = one if self.token is None else self.token + one

    def tie(self, x: torch.Tensor) -> torch.Tensor:
        return x if self.token is None or not torch.jit.is_tracing() else x + self.token


def plane_blocks_streamed(blocks: list[nn.Module], chunks, gain: float = 1.0, order: ChunkOrder | None = None) -> list[torch.Tensor]:
    """:func:`plane_block` of several ConvGnReLU3D / ConvBnReLU3D blocks on
    the same volume, consuming its chunks one at a time (``chunks`` may be a
    generator): each chunk goes through every block's taps as soon as it is
    built, so the graph never holds the whole input volume, only the blocks'
    (fewer-channel) outputs. Same values as :func:`plane_block` per block."""
    specs = [_block_conv(b, gain) for b in blocks]
    pushes = [_stream_conv3d(w, st, bias) for w, st, bias, _ in specs]
    parts: list[list[torch.Tensor]] = [[] for _ in blocks]
    for c in chunks:
        finished = []
        for i, push in enumerate(pushes):
            ready = push(c)
            parts[i].extend(ready)
            finished.extend(ready)
        if order is not None:  # the next chunk (built when the loop asks) waits for these
            order.done(finished if finished else [c])
    for i, push in enumerate(pushes):
        parts[i].extend(push(None))
    out = []
    for (_, _, _, norm), ps in zip(specs, parts):
        x = ps[0] if len(ps) == 1 else torch.cat(ps, 1)
        out.append(F.relu(plane_group_norm(x, norm)) if norm is not None else F.relu(x))
    return out


def plane_deconv3d(x, weight: torch.Tensor, bias: torch.Tensor | None = None) -> torch.Tensor:
    """``conv_transpose3d(x, weight, bias, stride=2, padding=1, output_padding=1)``
    (k=3) of depth-major x [B, D, Ci, H, W] -> [B, 2D, Co, 2H, 2W]. ``x`` may be
    a list of consecutive depth chunks (computed chunk by chunk: the 12*Co-channel
    intermediate then exists for one chunk at a time).

    Along each axis out[2m] = w1 x[m] and out[2m+1] = w2 x[m] + w0 x[m+1]. In
    H and W the four output phases come from one 2x2 conv (phase-packed output
    channels, then pixel_shuffle); in depth the taps are output channel blocks
    as in :func:`plane_conv3d`.
    """
    chunks = x if isinstance(x, (list, tuple)) else [x]
    ci, co = weight.shape[0], weight.shape[1]
    # phase kernel of tap index k along one axis: (parity, offset) -> tap or None
    tap = {(0, 0): 1, (0, 1): None, (1, 0): 2, (1, 1): 0}
    blocks = []
    for kd in range(3):
        wk = weight[:, :, kd]  # [Ci, Co, 3, 3]
        phase = torch.zeros(co, 2, 2, ci, 2, 2, dtype=weight.dtype, device=weight.device)
        for py in range(2):
            for px in range(2):
                for dy in range(2):
                    for dx in range(2):
                        ky, kx = tap[(py, dy)], tap[(px, dx)]
                        if ky is not None and kx is not None:
                            phase[:, py, px, :, dy, dx] = wk[:, :, ky, kx].t()
        blocks.append(phase.reshape(co * 4, ci, 2, 2))
    wcat = torch.cat(blocks, 0)  # [3 * 4Co, Ci, 2, 2], channel = (kd, co, py, px)
    bcat = None
    if bias is not None:  # on taps 1 (even planes) and 2 (odd planes): once per output
        b4 = bias.repeat_interleave(4)
        bcat = torch.cat([torch.zeros_like(b4), b4, b4])

    def taps(c):
        b, d, _, h, w = c.shape
        xp = F.pad(c.reshape(b * d, ci, h, w), (0, 1, 0, 1))
        return F.conv2d(xp, wcat, bcat).reshape(b, d, 3, co * 4, h, w)

    ys = [taps(c) for c in chunks]
    out = []
    for k, y in enumerate(ys):
        b, d, _, _, h, w = y.shape
        nxt = ys[k + 1][:, :1, 0] if k + 1 < len(ys) else _zero_plane(y[:, :, 0])
        even = y[:, :, 1]
        odd = y[:, :, 2] + torch.cat([y[:, 1:, 0], nxt], 1)
        both = torch.stack([even, odd], 2).reshape(b * d * 2, co * 4, h, w)
        out.append(F.pixel_shuffle(both, 2).reshape(b, d * 2, co, 2 * h, 2 * w))
    return out[0] if len(out) == 1 else torch.cat(out, 1)


def split_planes(x: torch.Tensor, planes: int | None, step: int) -> list[torch.Tensor]:
    """x [B, D, ...] as consecutive chunks of ``step`` planes when D (``planes``) is
    known while tracing, else as one chunk."""
    if planes is None or planes <= step:
        return [x]
    return [x[:, a:min(a + step, planes)] for a in range(0, planes, step)]


def plane_pointwise(x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """A 1x1x1 conv (no bias) of depth-major x [B, D, Ci, H, W]."""
    b, d = x.shape[0], x.shape[1]
    y = F.conv2d(x.reshape(b * d, x.shape[2], x.shape[3], x.shape[4]), weight.reshape(weight.shape[0], weight.shape[1], 1, 1))
    return y.reshape(b, d, y.shape[1], y.shape[2], y.shape[3])


def bn_affine(bn: nn.modules.batchnorm._BatchNorm) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode BatchNorm as ``y = x * scale + shift`` (per channel)."""
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    return scale, bn.bias - bn.running_mean * scale


def plane_group_norm(x: torch.Tensor, gn: nn.GroupNorm) -> torch.Tensor:
    """GroupNorm of depth-major x [B, D, C, H, W], with the same two-pass,
    innermost-first reductions as :class:`ExportableGroupNorm`."""
    b, d, c, h, w = x.shape
    g = gn.num_groups
    xg = x.reshape(b, d, g, c // g, h * w)
    mean = xg.mean(dim=4, keepdim=True).mean(dim=(1, 3), keepdim=True)
    centred = xg - mean
    var = (sum_square(centred, 4, True) / (h * w)).mean(dim=(1, 3), keepdim=True)
    inv = 1.0 / torch.sqrt(var + gn.eps)  # [B, 1, G, 1, 1]
    if not gn.affine:
        return (centred * inv).reshape(b, d, c, h, w)
    y = centred * (inv * gn.weight.view(1, 1, g, c // g, 1)) + gn.bias.view(1, 1, g, c // g, 1)
    return y.reshape(b, d, c, h, w)


def _norm_relu(x: torch.Tensor, norm: nn.Module) -> torch.Tensor:
    if isinstance(norm, nn.GroupNorm):
        return F.relu(plane_group_norm(x, norm))
    scale, shift = bn_affine(norm)
    return F.relu(x * scale.view(1, 1, -1, 1, 1) + shift.view(1, 1, -1, 1, 1))


def plane_block(block: nn.Module, chunks: list[torch.Tensor], gain: float = 1.0) -> torch.Tensor:
    """A ConvGnReLU3D / ConvBnReLU3D (k=3, pad 1) or :func:`deconv3d` block on
    ``gain`` times a depth-major volume (given as chunks); returns the whole
    output volume. The gain scales the conv weights (the conv is linear).

    BatchNorm (eval) is folded into the conv: its scale into the weights, its
    shift into the bias of the taps that every output sums once."""
    if isinstance(block, nn.Sequential):  # deconv3d: ConvTranspose3d, norm, ReLU
        x = chunks
        weight, norm = block[0].weight, block[1]
        weight = weight if gain == 1.0 else weight * gain
        if isinstance(norm, nn.GroupNorm):
            return F.relu(plane_group_norm(plane_deconv3d(x, weight), norm))
        scale, shift = bn_affine(norm)
        return F.relu(plane_deconv3d(x, weight * scale.view(1, -1, 1, 1, 1), shift))
    weight, stride, bias, norm = _block_conv(block, gain)
    parts = plane_conv3d(chunks, weight, stride, bias)
    x = parts[0] if len(parts) == 1 else torch.cat(parts, 1)
    return F.relu(x if norm is None else plane_group_norm(x, norm))
