"""2D feature extractors: image [B,3,H,W] -> features [B,32,H/4,W/4]."""
from __future__ import annotations

import torch
import torch.nn as nn

from pvamvs.models.layers import ConvBnReLU, ConvGnReLU, DeconvGnReLU

FEATURE_CHANNELS = 32


class UNetDS2GN(nn.Module):
    """PVA-MVSNet's feature net: a 4-level 2D U-Net with GroupNorm at full
    resolution, then two stride-2 stages down to 1/4 resolution, 32 channels.
    H and W must be multiples of 16 for the U-Net skips (32 with the 3D net)."""

    def __init__(self, base: int = 8):
        super().__init__()
        b = base
        self.conv1_0 = ConvGnReLU(3, b * 2, stride=2)
        self.conv2_0 = ConvGnReLU(b * 2, b * 4, stride=2)
        self.conv3_0 = ConvGnReLU(b * 4, b * 8, stride=2)
        self.conv4_0 = ConvGnReLU(b * 8, b * 16, stride=2)
        self.conv0_1 = ConvGnReLU(3, b)
        self.conv0_2 = ConvGnReLU(b, b)
        self.conv1_1 = ConvGnReLU(b * 2, b * 2)
        self.conv1_2 = ConvGnReLU(b * 2, b * 2)
        self.conv2_1 = ConvGnReLU(b * 4, b * 4)
        self.conv2_2 = ConvGnReLU(b * 4, b * 4)
        self.conv3_1 = ConvGnReLU(b * 8, b * 8)
        self.conv3_2 = ConvGnReLU(b * 8, b * 8)
        self.conv4_1 = ConvGnReLU(b * 16, b * 16)
        self.conv4_2 = ConvGnReLU(b * 16, b * 16)
        self.conv5_0 = DeconvGnReLU(b * 16, b * 8)
        self.conv5_1 = ConvGnReLU(b * 16, b * 8)
        self.conv5_2 = ConvGnReLU(b * 8, b * 8)
        self.conv6_0 = DeconvGnReLU(b * 8, b * 4)
        self.conv6_1 = ConvGnReLU(b * 8, b * 4)
        self.conv6_2 = ConvGnReLU(b * 4, b * 4)
        self.conv7_0 = DeconvGnReLU(b * 4, b * 2)
        self.conv7_1 = ConvGnReLU(b * 4, b * 2)
        self.conv7_2 = ConvGnReLU(b * 2, b * 2)
        self.conv8_0 = DeconvGnReLU(b * 2, b)
        self.conv8_1 = ConvGnReLU(b * 2, b)
        self.conv8_2 = ConvGnReLU(b, b)
        self.conv9_0 = ConvGnReLU(b, b * 2, 5, 2, 2)
        self.conv9_1 = ConvGnReLU(b * 2, b * 2)
        self.conv9_2 = ConvGnReLU(b * 2, b * 2)
        self.conv10_0 = ConvGnReLU(b * 2, b * 4, 5, 2, 2)
        self.conv10_1 = ConvGnReLU(b * 4, b * 4)
        self.conv10_2 = nn.Conv2d(b * 4, b * 4, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        c1 = self.conv1_0(x)
        c2 = self.conv2_0(c1)
        c3 = self.conv3_0(c2)
        c4 = self.conv4_0(c3)
        s0 = self.conv0_2(self.conv0_1(x))
        s1 = self.conv1_2(self.conv1_1(c1))
        s2 = self.conv2_2(self.conv2_1(c2))
        s3 = self.conv3_2(self.conv3_1(c3))
        y = self.conv5_0(self.conv4_2(self.conv4_1(c4)))
        y = self.conv6_0(self.conv5_2(self.conv5_1(torch.cat((y, s3), 1))))
        y = self.conv7_0(self.conv6_2(self.conv6_1(torch.cat((y, s2), 1))))
        y = self.conv8_0(self.conv7_2(self.conv7_1(torch.cat((y, s1), 1))))
        y = self.conv8_2(self.conv8_1(torch.cat((y, s0), 1)))
        y = self.conv9_2(self.conv9_1(self.conv9_0(y)))
        return self.conv10_2(self.conv10_1(self.conv10_0(y)))


class FeatureNet(nn.Module):
    """MVSNet's 8-layer 2D CNN with BatchNorm, output 1/4 resolution, 32 channels."""

    def __init__(self):
        super().__init__()
        self.conv0 = ConvBnReLU(3, 8, 3, 1, 1)
        self.conv1 = ConvBnReLU(8, 8, 3, 1, 1)
        self.conv2 = ConvBnReLU(8, 16, 5, 2, 2)
        self.conv3 = ConvBnReLU(16, 16, 3, 1, 1)
        self.conv4 = ConvBnReLU(16, 16, 3, 1, 1)
        self.conv5 = ConvBnReLU(16, 32, 5, 2, 2)
        self.conv6 = ConvBnReLU(32, 32, 3, 1, 1)
        self.feature = nn.Conv2d(32, 32, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv1(self.conv0(x))
        x = self.conv4(self.conv3(self.conv2(x)))
        return self.feature(self.conv6(self.conv5(x)))
