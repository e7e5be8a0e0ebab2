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


def plane_cross_entropy(prob: torch.Tensor, depth_values: torch.Tensor, depth_gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the probability volume against the ground-truth depth's plane.

    The target puts the ground truth's weight on the two hypotheses around it,
    split linearly (so it is exact between planes, in either sampling); pixels
    outside the hypotheses' range are left out. Not in the paper (whose loss is
    the L1 of the soft-argmin alone): L1 leaves the distribution's spread free,
    so the 4-plane confidence of an L1-trained model says little; this term makes
    the distribution peak where the depth is, which is what the confidence
    threshold of fusion assumes. prob [B,D,H,W], depth_values [B,D] monotonic,
    depth_gt/mask [B,H,W].
    """
    hyp = depth_values
    if bool((hyp[:, -1] < hyp[:, 0]).any()):
        hyp, prob = hyp.flip(1), prob.flip(1)
    b, d = hyp.shape
    g = depth_gt.reshape(b, -1)
    # Index of the hypothesis just below each ground-truth depth.
    lo = torch.searchsorted(hyp.contiguous(), g.contiguous(), right=True) - 1
    inside = (lo >= 0) & (lo < d - 1) & (mask.reshape(b, -1) > 0.5)
    if not bool(inside.any()):
        return prob.sum() * 0.0
    lo = lo.clamp(0, d - 2)
    h0, h1 = torch.gather(hyp, 1, lo), torch.gather(hyp, 1, lo + 1)
    t = ((g - h0) / (h1 - h0)).clamp(0, 1)
    logp = torch.log(prob.reshape(b, d, -1).clamp_min(1e-12))
    lp0 = torch.gather(logp, 1, lo.unsqueeze(1)).squeeze(1)
    lp1 = torch.gather(logp, 1, (lo + 1).unsqueeze(1)).squeeze(1)
    ce = -((1 - t) * lp0 + t * lp1)
    return ce[inside].mean()


def confidence_off_surface(confidence: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean 4-plane confidence over the pixels without valid ground truth (mask <= 0.5).

    Not in the paper. In scenes whose background is a void (no surface inside the
    depth range, as behind a real capture's object), every hypothesis is wrong
    there, so a sure estimate is an outlier that fusion keeps; this term teaches
    the confidence to say so. The L1 alone leaves those pixels free. confidence/mask
    [B,H,W]; 0 when every pixel has ground truth.
    """
    empty = mask <= 0.5
    if not bool(empty.any()):
        return confidence.sum() * 0.0
    return confidence[empty].mean()


def confidence_on_surface(
    confidence: torch.Tensor, depth_est: torch.Tensor, depth_gt: torch.Tensor, mask: torch.Tensor, rel_tol: float = 0.01, void_only: bool = False,
) -> torch.Tensor:
    """Mean shortfall of the 4-plane confidence (1 - confidence) over the pixels whose estimate is right.

    Not in the paper. The counterpart of confidence_off_surface: that term alone
    lowers the confidence everywhere, on the weakly textured objects as well as on
    the void, and fusion then drops those objects. This one holds the confidence up
    where the ground truth is valid and the depth is within rel_tol of it (1%: the
    4-plane window of D=192 and fusion's depth check), and leaves wrong estimates
    free. Which pixels count is not differentiated. ``void_only``: only in the samples
    that have pixels without ground truth (the objects in front of a void), so that
    floors and walls with depth, which look like a real capture's backdrop cloth, are
    not pushed up. confidence/depth_est/depth_gt/mask [B,H,W]; 0 when no pixel counts.
    """
    with torch.no_grad():
        right = (mask > 0.5) & ((depth_est - depth_gt).abs() <= rel_tol * depth_gt.abs())
        if void_only:
            right &= (mask <= 0.5).flatten(1).any(dim=1)[:, None, None]
    if not bool(right.any()):
        return confidence.sum() * 0.0
    return (1.0 - confidence[right]).mean()
