"""The depth network: N images + relative cameras + hypotheses -> depth, confidence."""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .aggregation import GatedAggregation, PixelGate, ReleasedVoxelGate, VarianceAggregation, VoxelGate
from .config import ModelConfig
from .features import FeatureNet, UNetDS2GN
from .heads import photometric_confidence, soft_argmin
from .regularization import CostRegNet, RegNetUS0GN
from .warping import warp_features


class DepthNet(nn.Module):
    """One pyramid level of (PVA-)MVSNet.

    forward(images [B,N,3,H,W] RGB in [0,1], src_rot [B,N-1,3,3],
    src_trans [B,N-1,3], depth_values [B,D]) -> dict with ``depth`` and
    ``confidence`` [B,H/4,W/4] and ``prob`` [B,D,H/4,W/4]. View 0 is the
    reference; rot/trans map reference feature pixels to each source's
    (see :func:`pvamvs.models.warping.relative_projection`).

    Submodules are named ``feature``, ``cost_regularization`` and
    ``volumegate`` as in the public checkpoints.
    """

    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        if config.arch == "mvsnet":
            self.feature = FeatureNet()
            self.cost_regularization = CostRegNet()
            self.aggregation = VarianceAggregation()
        else:
            self.feature = UNetDS2GN()
            self.cost_regularization = RegNetUS0GN()
            gate = {
                "vamvsnet": lambda: ReleasedVoxelGate(32, config.gate_norm),
                "vamvsnet-voxel": lambda: VoxelGate(32),
                "vamvsnet-pixel": lambda: PixelGate(32),
            }[config.arch]()
            self.aggregation = GatedAggregation(gate, squared=config.squared_difference)

    @property
    def volumegate(self) -> nn.Module | None:
        return getattr(self.aggregation, "volumegate", None)

    def features(self, images: torch.Tensor) -> torch.Tensor:
        b, n = images.shape[:2]
        f = self.feature(images.reshape(b * n, *images.shape[2:]))
        return f.reshape(b, n, *f.shape[1:])

    def forward(self, images, src_rot, src_trans, depth_values) -> dict[str, torch.Tensor]:
        feats = self.features(images)
        ref = feats[:, 0]
        num_src = feats.shape[1] - 1

        def warp(i: int) -> torch.Tensor:
            return warp_features(feats[:, i + 1], src_rot[:, i], src_trans[:, i], depth_values)

        volume = self.aggregation(ref, num_src, warp)
        cost = self.cost_regularization(volume)
        prob = F.softmax(cost * float(self.config.cost_sign), dim=1)
        return {
            "depth": soft_argmin(prob, depth_values),
            "confidence": photometric_confidence(prob),
            "prob": prob,
        }

    def state_dict_for_checkpoint(self) -> dict:
        """Keys as in the public checkpoints (``volumegate.*``, not ``aggregation.volumegate.*``)."""
        return {k.replace("aggregation.volumegate.", "volumegate."): v for k, v in self.state_dict().items()}

    def load_checkpoint_state(self, state: dict, strict: bool = True):
        mapped = {("aggregation." + k if k.startswith("volumegate.") else k): v for k, v in state.items()}
        return self.load_state_dict(mapped, strict=strict)


def build_model(config: ModelConfig) -> DepthNet:
    return DepthNet(config)
