"""Differentiable plane-sweep warping of source features into the reference view.

The camera algebra (``src_proj @ inv(ref_proj)``) is done outside the network:
by :func:`relative_projection` in torch for training, by the runtime in float64
NumPy for inference. The network only sees the resulting rotation and
translation, so the exported graph has no matrix inverse.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def relative_projection(ref_proj: torch.Tensor, src_proj: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rotation [...,3,3] and translation [...,3] of ``src_proj @ inv(ref_proj)``.

    Both projections are 4x4 ``K @ [R|t]`` matrices at feature resolution.
    The product is formed in float64 and returned in the input dtype.
    """
    rel = src_proj.double() @ torch.linalg.inv(ref_proj.double())
    return rel[..., :3, :3].to(src_proj.dtype), rel[..., :3, 3].to(src_proj.dtype)


def warp_features(
    src_fea: torch.Tensor, rot: torch.Tensor, trans: torch.Tensor, depth_values: torch.Tensor
) -> torch.Tensor:
    """Sample source features on the reference view's fronto-parallel planes.

    Args:
        src_fea: source features [B, C, H, W].
        rot, trans: relative projection [B, 3, 3] and [B, 3] (feature pixels).
        depth_values: hypotheses [B, D] in the reference camera.

    Returns:
        Warped features [B, C, D, H, W]; samples falling outside the source are 0.
        Bilinear sampling in the align_corners=True convention (pixel x maps to
        x / ((W-1)/2) - 1), as the public MVSNet code was written for.
    """
    b, c, h, w = src_fea.shape
    d = depth_values.shape[1]
    y = torch.arange(h, dtype=src_fea.dtype, device=src_fea.device)
    x = torch.arange(w, dtype=src_fea.dtype, device=src_fea.device)
    yy = y.view(h, 1).expand(h, w).reshape(-1)
    xx = x.view(1, w).expand(h, w).reshape(-1)
    xyz = torch.stack((xx, yy, torch.ones_like(xx)))  # [3, HW]
    rot_xyz = torch.matmul(rot, xyz)  # [B, 3, HW]
    proj = rot_xyz.unsqueeze(2) * depth_values.view(b, 1, d, 1) + trans.view(b, 3, 1, 1)  # [B,3,D,HW]
    z = proj[:, 2:3]
    # The reference nudges exact zeros to avoid a division by zero.
    z = torch.where(z == 0, z + 1e-4, z)
    # (W-1)/2 taken from the coordinate tensors rather than Python ints, so
    # that an ONNX export keeps H and W dynamic; the value is exact in float32.
    half_w = x[-1] / 2
    half_h = y[-1] / 2
    gx = proj[:, 0] / z[:, 0] / half_w - 1
    gy = proj[:, 1] / z[:, 0] / half_h - 1
    grid = torch.stack((gx, gy), dim=3).view(b, d * h, w, 2)
    warped = F.grid_sample(src_fea, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    return warped.view(b, c, d, h, w)


def sweep_grid(rot: torch.Tensor, trans: torch.Tensor, depth_values: torch.Tensor, h: int, w: int, like: torch.Tensor) -> torch.Tensor:
    """The sampling grid of :func:`warp_features` for the planes ``depth_values``
    [B, Dk], in ``grid_sample``'s ``align_corners=False`` normalisation: [B, Dk*h, w, 2].

    The pixel coordinate is formed exactly as in :func:`warp_features` (and the
    public code), then re-expressed for ``align_corners=False``: with zeros
    padding both conventions sample the same bilinear pixels, and only that one
    has onnxruntime's fast CPU kernel (a per-pixel plan shared by all channels,
    6-7x faster). The round trip moves a sample by ~1e-5 pixel at most.
    """
    b = rot.shape[0]
    d = depth_values.shape[1]
    y = torch.arange(h, dtype=like.dtype, device=like.device)
    x = torch.arange(w, dtype=like.dtype, device=like.device)
    yy = y.view(h, 1).expand(h, w).reshape(-1)
    xx = x.view(1, w).expand(h, w).reshape(-1)
    xyz = torch.stack((xx, yy, torch.ones_like(xx)))
    rot_xyz = torch.matmul(rot, xyz)  # [B, 3, HW]
    proj = rot_xyz.unsqueeze(2) * depth_values.view(b, 1, d, 1) + trans.view(b, 3, 1, 1)
    z = proj[:, 2:3]
    z = torch.where(z == 0, z + 1e-4, z)
    half_w = x[-1] / 2
    half_h = y[-1] / 2
    # align_corners=True normalised coordinates, as the reference forms them ...
    gx = proj[:, 0] / z[:, 0] / half_w - 1
    gy = proj[:, 1] / z[:, 0] / half_h - 1
    # ... the pixel they denote, and that pixel for align_corners=False.
    px = (gx + 1) * half_w
    py = (gy + 1) * half_h
    gx = (2 * px + 1) / (x[-1] + 1) - 1
    gy = (2 * py + 1) / (y[-1] + 1) - 1
    return torch.stack((gx, gy), dim=3).view(b, d * h, w, 2)


def warp_planes(src_fea: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Sample [B, C, h, w] features on a :func:`sweep_grid` grid: [B, C, Dk*h, w]."""
    return F.grid_sample(src_fea, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
