"""The cost volume's chunk stream as one ONNX ``Scan``: a graph whose size does
not grow with D.

The planes formulation builds the cost volume in chunks of depth planes and
feeds each chunk to the regulariser's first 3D convs (the blocks that read the
whole volume) as soon as it exists (:func:`pvamvs.models.layers.plane_blocks_streamed`).
Traced as is, every chunk is a copy of the same few hundred nodes. Here one chunk
is one step of a loop with a state:

- a stride-1 block keeps the previous chunk's three taps (``cur``) and the last
  plane of tap 0 of the chunk before it (``before``); a step finishes the
  previous chunk (its last plane needs this chunk's first tap-2 plane), so the
  first step's output is a dummy and the last chunk is finished after the loop;
- a stride-2 block keeps the last plane of its second tap; a step finishes the
  chunk it is given.

The step is traced once as the ``Scan`` body (:mod:`pvamvs.models.traced_loops`).
Values equal the unrolled stream's: the same convs on the same planes, summed
in the same order.

Conventions: volumes are depth-major ``[B, D, C, H, W]``; a chunk holds ``Dk``
planes; ``K = D / Dk`` chunks; scan outputs are ``[K, B, Dk', Co, H', W']``.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from pvamvs.models.layers import conv_tap_weights, deconv_finish, deconv_phase_weights, deconv_taps, plane_taps
from pvamvs.models.traced_loops import traced_scan, untraced


@dataclass
class StreamConv:
    """A k=3, pad-1 3D conv of a streamed block, gain and eval BatchNorm folded in:
    ``weight`` [Co, Ci, 3, 3, 3], ``bias`` [Co] or None, ``stride`` 1 or 2."""

    weight: torch.Tensor
    stride: int
    bias: torch.Tensor | None

    @property
    def channels(self) -> int:
        return int(self.weight.shape[0])

    def tap_weights(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        return untraced(conv_tap_weights, self.weight, self.stride, self.bias)


def initial_states(convs: list[StreamConv], b, dk: int, h, w, like: torch.Tensor) -> list[torch.Tensor]:
    """Zero states before the first chunk (sizes may be traced values)."""
    states: list[torch.Tensor] = []
    for conv in convs:
        co = conv.channels
        if conv.stride == 1:
            states.append(torch.zeros(b * dk, 3 * co, h, w, dtype=like.dtype, device=like.device))
            states.append(torch.zeros(b, 1, co, h, w, dtype=like.dtype, device=like.device))
        else:
            states.append(torch.zeros(b, 1, co, (h - 1) // 2 + 1, (w - 1) // 2 + 1, dtype=like.dtype, device=like.device))
    return states


def _finish(cur: torch.Tensor, before: torch.Tensor, after: torch.Tensor) -> torch.Tensor:
    """A stride-1 chunk from its taps [B, Dk, 3, Co, H, W] and its neighbours' boundary planes."""
    t0, t1, t2 = cur[:, :, 0], cur[:, :, 1], cur[:, :, 2]
    return t1 + torch.cat([before, t0[:, :-1]], 1) + torch.cat([t2[:, 1:], after], 1)


def stream_step(convs: list[StreamConv], states: list[torch.Tensor], chunk: torch.Tensor) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """One chunk [B, Dk, C, H, W] through every conv: (new states, one output chunk per conv).

    A stride-1 conv's state keeps its taps as the conv produced them,
    [B*Dk, 3*Co, H, W]: a loop's state or output that is a reshape would be
    copied into the loop's buffers each step, a conv's output is written there."""
    new: list[torch.Tensor] = []
    outs: list[torch.Tensor] = []
    b, dk, ci, h, w = chunk.shape
    i = 0
    for conv in convs:
        weight, bias = conv.tap_weights()
        co = conv.channels
        if conv.stride == 1:
            raw_prev, before = states[i], states[i + 1]
            i += 2
            raw = F.conv2d(chunk.reshape(b * dk, ci, h, w), weight, bias, padding=1)
            cur = raw_prev.reshape(b, dk, 3, co, h, w)
            outs.append(_finish(cur, before, raw.reshape(b, dk, 3, co, h, w)[:, :1, 2]))
            new += [raw, cur[:, -1:, 0]]
        else:
            before = states[i]
            i += 1
            y = plane_taps(chunk.reshape(b, dk // 2, 2 * ci, h, w), weight, 2, stride=2, bias=bias)
            first, second = y[:, :, 0], y[:, :, 1]
            outs.append(first + torch.cat([before, second[:, :-1]], 1))
            new.append(second[:, -1:])
    return new, outs


def assemble(convs: list[StreamConv], states: list[torch.Tensor], scans: list[torch.Tensor], b, dk: int, h, w, planes: int) -> list[torch.Tensor]:
    """The whole pre-norm output volumes [B, D', Co, H', W'] from the scan outputs
    and the final states (stride-1 blocks: the first output is the dummy, the last
    chunk is finished here). ``b``, ``h``, ``w``: the chunks' batch and plane size
    (traced values while tracing, so that no size is read off the placeholder's
    outputs); ``planes``: D."""
    out: list[torch.Tensor] = []
    i = 0
    for conv, scan in zip(convs, scans):
        co = conv.channels
        if conv.stride == 1:
            raw, before = states[i], states[i + 1]
            i += 2
            cur = raw.reshape(b, dk, 3, co, h, w)
            last = _finish(cur, before, torch.zeros_like(cur[:, :1, 2]))
            scan = torch.cat([scan[1:], last.unsqueeze(0)], 0)
            d, ho, wo = planes, h, w
        else:
            i += 1
            d, ho, wo = planes // 2, (h - 1) // 2 + 1, (w - 1) // 2 + 1
        # [K, B, Dk', Co, H', W'] -> [B, D', Co, H', W']
        out.append(scan.transpose(0, 1).reshape(b, d, co, ho, wo))
    return out


def scanned_conv3d(loops: list | None, d: int, dk: int):
    """``conv3d(volume, weight, stride, bias)`` for :func:`~pvamvs.models.layers.plane_block`:
    a k=3 3D conv of a whole depth-major volume [B, D, C, H, W] as one traced
    Scan over chunks of ``dk`` planes (``d`` = D, a multiple of ``dk``)."""

    def conv3d(volume, weight, stride, bias):
        conv = StreamConv(weight, stride, bias)
        b, c, h, w = volume.shape[0], volume.shape[2], volume.shape[3], volume.shape[4]
        init = initial_states([conv], b, dk, h, w, volume)

        def step(states, chunk):
            return stream_step([conv], states, chunk)

        out = traced_scan(loops, step, volume.reshape(b, d // dk, dk, c, h, w), [], init, 1)
        return assemble([conv], out[:len(init)], out[len(init):], b, dk, h, w, d)[0]

    return conv3d


def scanned_deconv3d(loops: list | None, d: int, dk: int):
    """``deconv3d(volume, weight, bias)`` for :func:`~pvamvs.models.layers.plane_block`:
    :func:`~pvamvs.models.layers.plane_deconv3d` of a whole volume as one traced
    Scan. Its state is the previous chunk's taps (a chunk is finished once the
    next one's first tap-0 plane exists): the first output is a dummy, the last
    chunk is finished after the loop."""

    def deconv3d(volume, weight, bias):
        co = int(weight.shape[1])
        wcat, bcat = untraced(deconv_phase_weights, weight, bias)
        b, c, h, w = volume.shape[0], volume.shape[2], volume.shape[3], volume.shape[4]
        # the state: the previous chunk's taps as the conv produced them, [B*Dk, 12*Co, H, W]
        init = [torch.zeros(b * dk, 12 * co, h, w, dtype=volume.dtype, device=volume.device)]

        def taps(raw):  # sizes from raw itself: the step is traced on its own
            return raw.reshape(raw.shape[0] // dk, dk, 3, 4 * co, raw.shape[2], raw.shape[3])

        def step(states, chunk):
            raw = deconv_taps(chunk, wcat, bcat, co, raw=True)
            # the output as pixel_shuffle leaves it, [B*2Dk, Co, 2H, 2W] (reshaped after the loop)
            return [raw], [deconv_finish(taps(states[0]), taps(raw)[:, :1, 0], co, raw=True)]

        (cur, scan) = traced_scan(loops, step, volume.reshape(b, d // dk, dk, c, h, w), [], init, 1)
        last = deconv_finish(taps(cur), torch.zeros_like(taps(cur)[:, :1, 0]), co, raw=True)
        whole = torch.cat([scan[1:], last.unsqueeze(0)], 0)  # [K, B*2Dk, Co, 2H, 2W]
        return whole.reshape(d // dk, b, 2 * dk, co, 2 * h, 2 * w).transpose(0, 1).reshape(b, 2 * d, co, 2 * h, 2 * w)

    return deconv3d
