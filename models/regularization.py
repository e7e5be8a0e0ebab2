"""3D U-Nets that turn an aggregated cost volume [B,32,D,H,W] into logits [B,D,H,W]."""
from __future__ import annotations

import torch
import torch.nn as nn

from pvamvs.models.chunk_scan import scanned_conv3d, scanned_deconv3d
from pvamvs.models.layers import (
    ChunkOrder,
    ConvBnReLU3D,
    ConvGnReLU3D,
    deconv3d,
    plane_block,
    plane_blocks_streamed,
    plane_conv3d,
    plane_pointwise,
    split_planes,
)

# Depth planes per chunk of the inputs of the convs that read a whole
# half-resolution (or finer) volume: bounds their 3-tap (12-phase for
# transposed convs) intermediates to a chunk.
DECONV_CHUNK = 8


class RegNetUS0GN(nn.Module):
    """PVA-MVSNet's regulariser: GroupNorm 3D U-Net in which conv0 and conv1
    both read the input volume, and a bias-free 1x1x1 probability conv."""

    def __init__(self, in_channels: int = 32):
        super().__init__()
        self.conv0 = ConvGnReLU3D(in_channels, 8)
        self.conv1 = ConvGnReLU3D(in_channels, 16, stride=2)
        self.conv2 = ConvGnReLU3D(16, 16)
        self.conv3 = ConvGnReLU3D(16, 32, stride=2)
        self.conv4 = ConvGnReLU3D(32, 32)
        self.conv5 = ConvGnReLU3D(32, 64, stride=2)
        self.conv6 = ConvGnReLU3D(64, 64)
        self.conv7 = deconv3d(64, 32, "gn")
        self.conv9 = deconv3d(32, 16, "gn")
        self.conv11 = deconv3d(16, 8, "gn")
        self.prob = nn.Conv3d(8, 1, 1, bias=False)

    def streamed_blocks(self) -> list[nn.Module]:
        """The blocks that read the input volume (consumed chunk by chunk)."""
        return [self.conv0, self.conv1]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        conv0 = self.conv0(x)
        conv1 = self.conv1(x)
        conv3 = self.conv3(conv1)
        conv5 = self.conv5(conv3)
        y = self.conv7(self.conv6(conv5)) + self.conv4(conv3)
        y = self.conv9(y) + self.conv2(conv1)
        y = self.conv11(y) + conv0
        return self.prob(y).squeeze(1)

    def forward_planes(self, chunks: list[torch.Tensor], gain: float = 1.0, planes: int | None = None,
                       order: ChunkOrder | None = None, loops: list | None = None) -> torch.Tensor:
        """The same function of ``gain * volume``, the volume depth-major
        [B, D, C, H, W] and given as depth chunks (see
        :func:`pvamvs.models.layers.plane_conv3d`), a list or a generator that
        builds each chunk when asked (the first convs then consume each chunk
        as it is built; ``order``, when given, is the :class:`ChunkOrder`
        the generator ties each chunk to), or as the streamed blocks' outputs
        (:class:`~pvamvs.models.layers.StreamedParts`): logits [B, D, H, W].
        ``planes``: D when known while tracing (the convs that read a whole
        finer volume then run in chunks); ``loops``: the exporter's list of
        traced loops (those chunks then run as one Scan each)."""
        block = _chunked(planes, loops)
        conv0, conv1 = plane_blocks_streamed(self.streamed_blocks(), chunks, gain, order)
        if order is not None:  # normalise conv0 now, not at the end: its pre-norm parts and the norm's temporaries then die early
            order.done([conv0])
            conv1 = order.tie(conv1)
        conv3 = block(self.conv3, conv1, 2)
        conv5 = plane_block(self.conv5, [conv3])
        y = block(self.conv7, plane_block(self.conv6, [conv5]), 8) + plane_block(self.conv4, [conv3])
        y = block(self.conv9, y, 4) + block(self.conv2, conv1, 2)
        y = block(self.conv11, y, 2) + conv0
        # [:, :, 0], not squeeze(2): after a Scan the exporter no longer knows that axis is 1 and exports squeeze as an If
        return plane_pointwise(y, self.prob.weight)[:, :, 0]


def _chunked(planes: int | None, loops: list | None):
    """``block(b, volume, k)``: :func:`plane_block` of a volume of D/k planes, in
    chunks of DECONV_CHUNK planes when D is known (bounding the blocks' 3-tap or
    12-phase intermediates to a chunk): one traced Scan when ``loops`` is given
    and the chunks divide the volume, else the chunks unrolled."""

    def block(b: nn.Module, volume: torch.Tensor, k: int) -> torch.Tensor:
        d = None if planes is None else planes // k
        if loops is not None and d is not None and d > DECONV_CHUNK and d % DECONV_CHUNK == 0:
            return plane_block(b, volume, 1.0, scanned_conv3d(loops, d, DECONV_CHUNK), scanned_deconv3d(loops, d, DECONV_CHUNK))
        return plane_block(b, split_planes(volume, d, DECONV_CHUNK))

    return block


class CostRegNet(nn.Module):
    """MVSNet's BatchNorm 3D U-Net with a 3x3x3 probability conv."""

    def __init__(self, in_channels: int = 32):
        super().__init__()
        self.conv0 = ConvBnReLU3D(in_channels, 8)
        self.conv1 = ConvBnReLU3D(8, 16, stride=2)
        self.conv2 = ConvBnReLU3D(16, 16)
        self.conv3 = ConvBnReLU3D(16, 32, stride=2)
        self.conv4 = ConvBnReLU3D(32, 32)
        self.conv5 = ConvBnReLU3D(32, 64, stride=2)
        self.conv6 = ConvBnReLU3D(64, 64)
        self.conv7 = deconv3d(64, 32, "bn")
        self.conv9 = deconv3d(32, 16, "bn")
        self.conv11 = deconv3d(16, 8, "bn")
        self.prob = nn.Conv3d(8, 1, 3, stride=1, padding=1)

    def streamed_blocks(self) -> list[nn.Module]:
        """See :meth:`RegNetUS0GN.streamed_blocks`."""
        return [self.conv0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        conv0 = self.conv0(x)
        conv2 = self.conv2(self.conv1(conv0))
        conv4 = self.conv4(self.conv3(conv2))
        y = self.conv6(self.conv5(conv4))
        y = conv4 + self.conv7(y)
        y = conv2 + self.conv9(y)
        y = conv0 + self.conv11(y)
        return self.prob(y).squeeze(1)

    def forward_planes(self, chunks: list[torch.Tensor], gain: float = 1.0, planes: int | None = None,
                       order: ChunkOrder | None = None, loops: list | None = None) -> torch.Tensor:
        """See :meth:`RegNetUS0GN.forward_planes`."""
        block = _chunked(planes, loops)
        (conv0,) = plane_blocks_streamed(self.streamed_blocks(), chunks, gain, order)
        conv2 = block(self.conv2, block(self.conv1, conv0, 1), 2)
        conv4 = plane_block(self.conv4, [plane_block(self.conv3, [conv2])])
        y = plane_block(self.conv6, [plane_block(self.conv5, [conv4])])
        y = conv4 + block(self.conv7, y, 8)
        y = conv2 + block(self.conv9, y, 4)
        y = conv0 + block(self.conv11, y, 2)
        logits = plane_conv3d([y], self.prob.weight, 1, self.prob.bias)[0]
        return logits[:, :, 0]
