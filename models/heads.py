"""From a probability volume to depth and confidence."""
from __future__ import annotations

import torch


def soft_argmin(prob: torch.Tensor, depth_values: torch.Tensor) -> torch.Tensor:
    """Expected depth: ``sum_d p_d * depth_d``. prob [B,D,H,W], depth_values [B,D]."""
    return torch.sum(prob * depth_values.view(*depth_values.shape, 1, 1), dim=1)


def check_band(band: int) -> int:
    """A confidence band: an even number of planes >= 2 (the reference's is 4)."""
    if band < 2 or band % 2:
        raise ValueError(f"the confidence band must be an even number of planes >= 2, got {band}")
    return band


def photometric_confidence(prob: torch.Tensor, band: int = 4) -> torch.Tensor:
    """Probability mass of the ``band`` planes idx-(band/2-1)..idx+band/2 around the estimate.

    ``idx = trunc(sum_d p_d * d)`` as in the reference implementations, whose band is
    4 (idx-1..idx+2); planes outside [0, D) count zero. Computed with a band mask
    rather than a gather so that it exports as plain elementwise ops.
    """
    check_band(band)
    d = prob.shape[1]
    planes = torch.arange(d, dtype=prob.dtype, device=prob.device).view(1, d, 1, 1)
    # idx >= 0 always, so floor is trunc.
    idx = torch.floor(torch.sum(prob * planes, dim=1, keepdim=True))
    mask = (planes >= idx - (band // 2 - 1)) & (planes <= idx + band // 2)
    return torch.sum(prob * mask.to(prob.dtype), dim=1)
