"""Training losses."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def masked_l1(depth_est: torch.Tensor, depth_gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean absolute depth error over valid pixels (mask > 0.5), the paper's loss."""
    valid = mask > 0.5
    if not bool(valid.any()):
        return depth_est.sum() * 0.0
    return F.l1_loss(depth_est[valid], depth_gt[valid])
