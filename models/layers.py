"""Convolution blocks shared by the feature nets and cost regularisers.

Attribute names (``conv``, ``gn``, ``bn``) follow the public PVA-MVSNet and
MVSNet_pytorch code so that their checkpoints load without key renaming.
"""
from __future__ import annotations

import contextlib

import torch
import torch.nn as nn
import torch.nn.functional as F

from pvamvs.models.traced_loops import untraced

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


def sum_leading(x: torch.Tensor) -> torch.Tensor:
    """``x.sum(0)`` for a small leading axis (the sources), as a row of ones times
    ``x`` [S, -1]: onnxruntime runs that MatMul 3-4x faster than ReduceSum over
    a leading axis (a GEMV that reads ``x`` once)."""
    n = int(x.shape[0])
    return (x.new_ones(1, n) @ x.reshape(n, -1)).reshape(x.shape[1:])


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
        # x viewed as [B, G, C/G, *spatial]: the channel split is static, so the
        # graph reads only B and the spatial sizes, and the result is formed in
        # that layout and viewed back (a traced GroupNorm is otherwise ~70 nodes
        # of shape arithmetic, most of an exported feature net).
        # No -1 in the shape: a batch of 0 images (format 2, every view cached) must reshape too.
        g, cg = self.num_groups, self.num_channels // self.num_groups
        spatial = x.shape[2:]
        xg = x.reshape(x.shape[0], g, cg, *spatial)
        last = xg.dim() - 1
        rows = list(range(2, last))  # the group's channels and the outer spatial axes
        mean = xg.mean(dim=last, keepdim=True).mean(dim=rows, keepdim=True)
        centred = xg - mean
        # sum of squares over the innermost axis without a centred**2 tensor
        var = (sum_square(centred, last, True) / spatial[-1]).mean(dim=rows, keepdim=True)
        inv = 1.0 / torch.sqrt(var + self.eps)  # [B, G, 1, ...]
        if not self.affine:
            return (centred * inv).reshape_as(x)
        # per-channel scale folded with the group's 1/std: two passes over x, not three
        view = (1, g, cg) + (1,) * len(spatial)
        return (centred * (inv * self.weight.view(view)) + self.bias.view(view)).reshape_as(x)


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


def plane_taps(x: torch.Tensor, weight: torch.Tensor, taps: int, stride: int = 1, padding: int = 1, bias=None) -> torch.Tensor:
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


def conv_tap_weights(weight: torch.Tensor, stride: int, bias: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The 2D conv whose output channel blocks are a k=3 3D conv's depth taps.

    stride 1: [T0; T1; T2] (3*Co channels), the bias on the centre tap (once per output).
    stride 2: planes paired as 2*Ci channels, [T1 | T2 ; 0 | T0] (2*Co channels).
    """
    co = weight.shape[0]
    zb = torch.zeros(co, dtype=weight.dtype, device=weight.device)
    if stride == 1:
        wcat = torch.cat([weight[:, :, 0], weight[:, :, 1], weight[:, :, 2]], 0)
        return wcat, None if bias is None else torch.cat([zb, bias, zb])
    zero = torch.zeros_like(weight[:, :, 0])
    wpair = torch.cat([torch.cat([weight[:, :, 1], weight[:, :, 2]], 1), torch.cat([zero, weight[:, :, 0]], 1)], 0)
    return wpair, None if bias is None else torch.cat([bias, zb])


def _stream_conv3d(weight: torch.Tensor, stride: int, bias: torch.Tensor | None):
    """:func:`plane_conv3d` as a consumer of chunks that arrive one by one:
    returns ``push(chunk_or_None) -> list of finished output chunks`` (None
    ends the volume). An output chunk is formed as soon as its neighbour's
    taps exist, so at most two chunks' taps are alive at a time."""
    state = {"prev": None, "cur": None}
    if stride not in (1, 2):
        raise ValueError("plane_conv3d supports strides 1 and 2")
    wcat, bcat = conv_tap_weights(weight, stride, bias)
    if stride == 1:

        def push(c):
            prev, cur = state["prev"], state["cur"]
            y = None if c is None else plane_taps(c, wcat, 3, bias=bcat)
            out = []
            if cur is not None:  # finish the chunk before this one
                t0, t1, t2 = cur[:, :, 0], cur[:, :, 1], cur[:, :, 2]
                before = prev[:, -1:, 0] if prev is not None else _zero_plane(t0)
                after = y[:, :1, 2] if y is not None else _zero_plane(t2)
                out.append(t1 + torch.cat([before, t0[:, :-1]], 1) + torch.cat([t2[:, 1:], after], 1))
            state["prev"], state["cur"] = cur, y
            return out
        return push
    def push2(c):
        if c is None:
            return []
        b, dk, ci, h, w = c.shape
        y = plane_taps(c.reshape(b, dk // 2, 2 * ci, h, w), wcat, 2, stride=2, bias=bcat)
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


def stream_conv(block: nn.Module, gain: float = 1.0) -> tuple[torch.Tensor, int, torch.Tensor | None]:
    """(weight, stride, bias) of a streamed block's conv: gain and eval BatchNorm folded in."""
    weight, stride, bias, _ = _block_conv(block, gain)
    return weight, stride, bias


class StreamedParts(list):
    """The pre-norm outputs of the streamed blocks, computed elsewhere (the
    chunk Scan of :mod:`pvamvs.models.chunk_scan`): passed where
    :func:`plane_blocks_streamed` takes chunks, it skips the streaming."""


def plane_blocks_streamed(blocks: list[nn.Module], chunks, gain: float = 1.0, order: ChunkOrder | None = None) -> list[torch.Tensor]:
    """:func:`plane_block` of several ConvGnReLU3D / ConvBnReLU3D blocks on
    the same volume, consuming its chunks one at a time (``chunks`` may be a
    generator): each chunk goes through every block's taps as soon as it is
    built, so the graph never holds the whole input volume, only the blocks'
    (fewer-channel) outputs. Same values as :func:`plane_block` per block."""
    specs = [_block_conv(b, gain) for b in blocks]
    if isinstance(chunks, StreamedParts):
        return [F.relu(plane_group_norm(x, norm)) if norm is not None else F.relu(x) for (_, _, _, norm), x in zip(specs, chunks)]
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


def deconv_phase_weights(weight: torch.Tensor, bias: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The 2x2 phase-packed conv of :func:`plane_deconv3d`: [3 * 4Co, Ci, 2, 2]
    with channel = (kd, co, py, px), and its bias (or None)."""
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
    wcat = torch.cat(blocks, 0)
    if bias is None:
        return wcat, None
    b4 = bias.repeat_interleave(4)  # on taps 1 (even planes) and 2 (odd planes): once per output
    return wcat, torch.cat([torch.zeros_like(b4), b4, b4])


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
    co = weight.shape[1]
    wcat, bcat = untraced(deconv_phase_weights, weight, bias)
    ys = [deconv_taps(c, wcat, bcat, co) for c in chunks]
    out = []
    for k, y in enumerate(ys):
        nxt = ys[k + 1][:, :1, 0] if k + 1 < len(ys) else _zero_plane(y[:, :, 0])
        out.append(deconv_finish(y, nxt, co))
    return _whole(out)


def deconv_taps(c: torch.Tensor, wcat: torch.Tensor, bcat: torch.Tensor | None, co: int, raw: bool = False) -> torch.Tensor:
    """The phase-packed taps of a chunk [B, Dk, Ci, H, W] -> [B, Dk, 3, 4Co, H, W]
    (``raw``: as the conv leaves them, [B*Dk, 12Co, H, W])."""
    b, d, ci, h, w = c.shape
    xp = F.pad(c.reshape(b * d, ci, h, w), (0, 1, 0, 1))
    y = F.conv2d(xp, wcat, bcat)
    return y if raw else y.reshape(b, d, 3, co * 4, h, w)


def deconv_finish(y: torch.Tensor, nxt: torch.Tensor, co: int, raw: bool = False) -> torch.Tensor:
    """A chunk's transposed-conv output [B, 2Dk, Co, 2H, 2W] from its taps and
    the next chunk's first tap-0 plane ``nxt`` (zeros after the last chunk);
    ``raw``: as pixel_shuffle leaves it, [B*2Dk, Co, 2H, 2W]."""
    b, d, _, _, h, w = y.shape
    even = y[:, :, 1]
    odd = y[:, :, 2] + torch.cat([y[:, 1:, 0], nxt], 1)
    both = torch.stack([even, odd], 2).reshape(b * d * 2, co * 4, h, w)
    out = F.pixel_shuffle(both, 2)
    return out if raw else out.reshape(b, d * 2, co, 2 * h, 2 * w)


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


def _whole(parts: list[torch.Tensor]) -> torch.Tensor:
    return parts[0] if len(parts) == 1 else torch.cat(parts, 1)


def plane_block(block: nn.Module, chunks, gain: float = 1.0, conv3d=None, deconv3d=None) -> torch.Tensor:
    """A ConvGnReLU3D / ConvBnReLU3D (k=3, pad 1) or :func:`deconv3d` block on
    ``gain`` times a depth-major volume (given as chunks); returns the whole
    output volume. The gain scales the conv weights (the conv is linear).

    BatchNorm (eval) is folded into the conv: its scale into the weights, its
    shift into the bias of the taps that every output sums once.
    ``conv3d(chunks, weight, stride, bias)`` and ``deconv3d(chunks, weight, bias)``
    compute the pre-norm volume: by default :func:`plane_conv3d` (concatenated)
    and :func:`plane_deconv3d` (see :mod:`pvamvs.models.chunk_scan` for the
    traced-loop versions, which take the whole volume)."""
    conv3d = conv3d or (lambda x, w, s, b: _whole(plane_conv3d(x, w, s, b)))
    deconv3d = deconv3d or plane_deconv3d
    if isinstance(block, nn.Sequential):  # deconv3d: ConvTranspose3d, norm, ReLU
        weight, norm = block[0].weight, block[1]
        weight = weight if gain == 1.0 else weight * gain
        if isinstance(norm, nn.GroupNorm):
            return F.relu(plane_group_norm(deconv3d(chunks, weight, None), norm))
        scale, shift = bn_affine(norm)
        return F.relu(deconv3d(chunks, weight * scale.view(1, -1, 1, 1, 1), shift))
    weight, stride, bias, norm = _block_conv(block, gain)
    x = conv3d(chunks, weight, stride, bias)
    return F.relu(x if norm is None else plane_group_norm(x, norm))
