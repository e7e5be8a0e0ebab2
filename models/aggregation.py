"""Cost-volume construction: how N views become one [B,C,D,H,W] volume.

* :class:`VarianceAggregation` - MVSNet: variance of all N feature volumes.
* :class:`GatedAggregation` - PVA-MVSNet: per-source difference volumes
  ``s_i`` reweighted by ``(1 + w_i)`` and averaged over the N-1 sources, with
  ``w_i`` from one of the gates below.

Gates (input ``s_i`` [B,C,D,H,W], output ``w_i`` broadcastable to it):

* :class:`ReleasedVoxelGate` - the public code's ``volumegatelight``:
  two 1x1x1 convs with BatchNorm (or GroupNorm) and ReLU, no sigmoid.
* :class:`VoxelGate` - the paper's voxel-wise VA-Net: 1x1x1 convs with
  GroupNorm + ReLU, sigmoid output [B,1,D,H,W].
* :class:`PixelGate` - the paper's pixel-wise PA-Net: the volume is max-pooled
  over depth, two 2D convs with GroupNorm + ReLU, sigmoid output [B,1,1,H,W].
"""
from __future__ import annotations

from typing import Callable

import torch
import torch.nn as nn

from pvamvs.models.layers import ExportableGroupNorm, groups_for, sum_leading

Warp = Callable[[int], torch.Tensor]


def _inplace_ok() -> bool:
    """Inference in eager mode (no autograd, not tracing): the aggregations
    may update their volumes in place, as the public code does in eval."""
    return not torch.is_grad_enabled() and not torch.jit.is_tracing() and not torch.onnx.is_in_onnx_export()


def _gate_stage(cin: int, norm: str) -> nn.Sequential:
    layer = nn.BatchNorm3d(1) if norm == "bn" else ExportableGroupNorm(1, 1)
    return nn.Sequential(nn.Conv3d(cin, 1, 1, bias=True), layer, nn.ReLU(inplace=True))


class ReleasedVoxelGate(nn.Sequential):
    def __init__(self, channels: int = 32, norm: str = "bn"):
        super().__init__(_gate_stage(channels, norm), _gate_stage(1, norm))


class VoxelGate(nn.Module):
    def __init__(self, channels: int = 32, hidden: int = 8):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv3d(channels, hidden, 1, bias=False),
            ExportableGroupNorm(groups_for(hidden), hidden),
            nn.ReLU(inplace=True),
            nn.Conv3d(hidden, 1, 1, bias=True),
        )

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(s))


class PixelGate(nn.Module):
    def __init__(self, channels: int = 32, hidden: int = 16):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(channels, hidden, 3, padding=1, bias=False),
            ExportableGroupNorm(groups_for(hidden), hidden),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, 1, 3, padding=1, bias=True),
        )

    def forward(self, s: torch.Tensor) -> torch.Tensor:
        pooled = s.amax(dim=2)  # [B,C,H,W]: the strongest evidence along the ray
        return torch.sigmoid(self.net(pooled)).unsqueeze(2)


class GatedAggregation(nn.Module):
    """``sum_i (1 + w_i) * s_i / (N-1)``, one source at a time so that at most
    one warped volume is alive besides the running sum."""

    def __init__(self, gate: nn.Module, squared: bool = True):
        super().__init__()
        self.volumegate = gate
        self.squared = squared

    @property
    def depth_local(self) -> bool:
        """True when plane d of the result depends on plane d of the inputs only
        (so the volume can be built in depth chunks): the released gate with
        BatchNorm (eval mode). GroupNorm statistics and the pixel gate's
        depth max-pool span all planes."""
        gate = self.volumegate
        return isinstance(gate, ReleasedVoxelGate) and not any(isinstance(m, nn.GroupNorm) for m in gate.modules())

    def forward(self, ref: torch.Tensor, num_src: int, warp: Warp) -> torch.Tensor:
        ref_volume = ref.unsqueeze(2)
        if _inplace_ok():
            return self._forward_inplace(ref_volume, num_src, warp)
        total = None
        for i in range(num_src):
            s = warp(i) - ref_volume
            if self.squared:
                s = s * s
            term = (self.volumegate(s) + 1) * s
            total = term if total is None else total + term
        return total / num_src

    def _forward_inplace(self, ref_volume: torch.Tensor, num_src: int, warp: Warp) -> torch.Tensor:
        """The same sum with in-place updates (no autograd): as the public
        code runs it in eval, 1.2-1.4x faster in torch eager than allocating a
        fresh 5D volume per operation, and the same values bit for bit."""
        total = None
        for i in range(num_src):
            s = warp(i).sub_(ref_volume)
            if self.squared:
                s = s.mul_(s)
            term = s.mul_(self.volumegate(s).add_(1))
            total = term if total is None else total.add_(term)
            del s, term
        return total.div_(num_src)

    def forward_batched(self, ref: torch.Tensor, warped: torch.Tensor, num_src: int) -> torch.Tensor:
        """The inference formulation: all ``num_src`` sources at once. ``ref`` [B, C, H, W],
        ``warped`` [S, B, C, Dk, H, W] -> ``sum_i (1 + w_i) s_i`` [B, C, Dk, H, W]: the
        volume is this times :meth:`batched_gain`, a gain the caller folds into
        the next (linear) conv. One plane may come without its depth axis,
        ``warped`` [S, B, C, H, W] -> [B, C, H, W] (a Squeeze of the result would run
        in onnxruntime as a copy of the plane inside an If)."""
        one_plane = warped.dim() == 5
        n_src, b, c = num_src, warped.shape[1], warped.shape[2]
        s = warped - (ref if one_plane else ref.unsqueeze(2))
        if self.squared:
            s = s * s
        flat = s.reshape(n_src * b, c, 1, s.shape[-2], s.shape[-1]) if one_plane else s.flatten(0, 1)
        gate = self.volumegate(flat)
        # [S*B, 1, Dk or 1, H, W] (the pixel gate spans all planes) -> [S, B, 1, ...] like s
        term = (gate.reshape(n_src, b, 1, *gate.shape[3 if one_plane else 2 :]) + 1) * s
        return sum_leading(term)

    @staticmethod
    def batched_gain(num_src: int) -> float:
        """The factor that makes :meth:`forward_batched`'s sum the mean."""
        return 1.0 / num_src


class VarianceAggregation(nn.Module):
    """MVSNet's variance over the reference and all sources."""

    depth_local = True

    def forward(self, ref: torch.Tensor, num_src: int, warp: Warp) -> torch.Tensor:
        ref_volume = ref.unsqueeze(2)
        n = num_src + 1
        if _inplace_ok():  # MVSNet_pytorch's eval path: in-place sums, same values
            vsum, vsq = None, None
            for i in range(num_src):
                v = warp(i)
                vsum = v + ref_volume if vsum is None else vsum.add_(v)
                vsq = (v.mul_(v).add_(ref_volume * ref_volume)) if vsq is None else vsq.add_(v.mul_(v))
                del v
            return vsq.div_(n).sub_(vsum.div_(n).pow_(2))
        vsum = ref_volume
        vsq = ref_volume * ref_volume
        for i in range(num_src):
            v = warp(i)
            vsum = vsum + v
            vsq = vsq + v * v
        return vsq / n - (vsum / n) ** 2

    def forward_batched(self, ref: torch.Tensor, warped: torch.Tensor, num_src: int) -> torch.Tensor:
        """See :meth:`GatedAggregation.forward_batched`: returns ``n * sum v^2 -
        (sum v)^2``, which times :meth:`batched_gain` (1/n^2) is the variance."""
        n = num_src + 1
        ref_volume = ref if warped.dim() == 5 else ref.unsqueeze(2)
        vsum = sum_leading(warped) + ref_volume
        vsq = sum_leading(warped * warped) + ref_volume * ref_volume
        return vsq * float(n) - vsum * vsum

    @staticmethod
    def batched_gain(num_src: int) -> float:
        """The factor that makes :meth:`forward_batched`'s result the variance."""
        return 1.0 / ((num_src + 1) ** 2)
