"""Convolution blocks shared by the feature nets and cost regularisers.

Attribute names (``conv``, ``gn``, ``bn``) follow the public PVA-MVSNet and
MVSNet_pytorch code so that their checkpoints load without key renaming.
"""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F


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
        if not torch.onnx.is_in_onnx_export():
            return super().forward(x)
        shape = x.shape
        g = x.reshape(shape[0], self.num_groups, -1, shape[-1])
        mean = g.mean(dim=3, keepdim=True).mean(dim=2, keepdim=True)
        centred = g - mean
        var = (centred * centred).mean(dim=3, keepdim=True).mean(dim=2, keepdim=True)
        y = (centred / torch.sqrt(var + self.eps)).reshape(shape)
        if self.affine:
            view = [1, -1] + [1] * (x.dim() - 2)
            y = y * self.weight.view(view) + self.bias.view(view)
        return y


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
