"""The depth network: N images + relative cameras + hypotheses -> depth, confidence."""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from pvamvs.models.aggregation import GatedAggregation, PixelGate, ReleasedVoxelGate, VarianceAggregation, VoxelGate
from pvamvs.models.config import ModelConfig
from pvamvs.models.features import FeatureNet, UNetDS2GN
from pvamvs.models.heads import photometric_confidence, soft_argmin
from pvamvs.models.layers import ChunkOrder, active_formulation
from pvamvs.models.regularization import CostRegNet, RegNetUS0GN
from pvamvs.models.warping import sweep_grid, warp_features, warp_planes

# Depth planes per chunk of the "planes" formulation's cost volume: small
# enough that a chunk's warped features stay in cache, large enough that the
# graph stays small (D / PLANE_CHUNK chunks).
PLANE_CHUNK = 4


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
        # Set by the exporter while it traces a graph whose D is fixed.
        self.static_depth: int | None = None
        self.plane_chunk = PLANE_CHUNK
        # planes formulation: warp and aggregate each depth plane on its own
        # within a chunk (see forward_planes); False warps a chunk at once
        self.warp_per_plane = True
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
        if active_formulation() == "planes":
            return self.forward_planes(images, src_rot, src_trans, depth_values)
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

    def per_view_features(self, images: torch.Tensor, slots: int | None = None) -> torch.Tensor:
        """:meth:`features`, one view at a time (same values: the feature nets
        are per image), so that one image's full-resolution activations are
        alive at a time. ``slots``: an upper bound of the view count while
        tracing (views beyond the actual count are empty slices)."""
        n = images.shape[1] if slots is None else slots
        return torch.cat([self.features(images[:, j:j + 1]) for j in range(int(n))], 1)

    def forward_planes(self, images, src_rot, src_trans, depth_values, chunk: int | None = None, features=None) -> dict[str, torch.Tensor]:
        """The inference formulation of :meth:`forward` (what ``pva-export`` traces).

        Same function, same weights, eval mode only; differs from ``forward``
        by float rounding (~1e-6 relative). The cost volume is built and fed to
        the regulariser's first convs in chunks of ``chunk`` depth planes
        (when the aggregation is depth-local and D is known at trace time), so
        neither the N-1 warped volumes nor the full 32-channel cost volume is
        ever held; volumes are depth-major and 3D convs run as 2D convs
        (:mod:`pvamvs.models.layers`); warping uses ``grid_sample``'s fast
        ``align_corners=False`` path (:func:`pvamvs.models.warping.sweep_grid`).
        ``features`` [B, N, C, H/4, W/4], when given, replaces ``self.features(images)``.
        """
        if self.training:
            raise RuntimeError("the planes formulation is for inference: call .eval() first")
        if features is None:
            features = self.per_view_features(images)
        feats = features
        b, n, c, h, w = feats.shape
        ref = feats[:, 0]
        # N is fixed in an exported graph: a Python int here keeps the
        # aggregation's constants (1/S, 1/N^2) out of the graph's arithmetic.
        num_src = int(n) - 1
        # D is a Python int in eager mode; while tracing it is a traced size,
        # and only the exporter knows whether it is fixed (one D for all levels).
        d = self.static_depth if torch.jit.is_tracing() else depth_values.shape[1]
        step = chunk or self.plane_chunk
        if isinstance(d, int) and self.aggregation.depth_local:
            bounds = [(k, min(k + step, d)) for k in range(0, d, step)]
        else:  # one chunk of all planes (a D that varies between levels, or a depth-global gate)
            bounds = [(0, None)]
        # all sources as one batch: [S*B, ...] in (s, b) order, so that sums
        # over sources reduce the leading axis (onnxruntime's fast reduction)
        srcs = feats[:, 1:].transpose(0, 1).reshape(num_src * b, c, h, w)
        rot = src_rot.transpose(0, 1).reshape(num_src * b, 3, 3)
        trans = src_trans.transpose(0, 1).reshape(num_src * b, 3)
        order = ChunkOrder()

        def chunks():
            # built lazily: the regulariser's first convs take each chunk's
            # taps as soon as it exists, so the traced graph (and onnxruntime's
            # execution order) never holds the whole 32-channel volume
            for d0, d1 in bounds:
                dv = order.tie(depth_values[:, d0:d1])
                dk = dv.shape[1]
                dv = dv.unsqueeze(0).expand(num_src, b, dk).reshape(num_src * b, dk)
                grid = sweep_grid(rot, trans, dv, h, w, feats)
                if d1 is None or not self.warp_per_plane:
                    warped = warp_planes(srcs, grid).view(num_src, b, c, dk, h, w)
                    volume = self.aggregation.forward_batched(ref, warped, num_src)  # / gain: [B, C, Dk, h, w]
                    yield volume.transpose(1, 2)  # depth-major [B, Dk, C, h, w]
                    continue
                # One plane at a time: onnxruntime's GridSample is ~25% faster per
                # sample on one plane's grid than on several, and the plane's
                # warped features are aggregated while still in cache; the planes
                # are stacked depth-major directly (no transpose of the chunk).
                grid = grid.view(num_src * b, d1 - d0, h, w, 2)
                planes_k = []
                for k in range(d1 - d0):
                    warped = warp_planes(srcs, grid[:, k]).view(num_src, b, c, h, w)
                    planes_k.append(self.aggregation.forward_batched(ref, warped, num_src))
                yield torch.stack(planes_k, 1)  # depth-major [B, Dk, C, h, w]

        gain = self.aggregation.batched_gain(num_src)
        planes = d if isinstance(d, int) else None
        cost = self.cost_regularization.forward_planes(chunks(), gain, planes, order) * float(self.config.cost_sign)
        # softmax over D spelled out: onnxruntime's Softmax on a non-last axis transposes twice
        e = torch.exp(cost - cost.amax(dim=1, keepdim=True))
        prob = e / e.sum(dim=1, keepdim=True)
        return {
            "depth": soft_argmin(prob, depth_values),
            "confidence": photometric_confidence(prob),
            "prob": prob,
        }

    def forward_cached(self, images, src_rot, src_trans, depth_values, cached_features, feature_given) -> dict[str, torch.Tensor]:
        """:meth:`forward_planes` with a feature cache (the format-2 graph).

        Views i with ``feature_given[i]`` take ``cached_features[:, i]``; only the
        others go through the feature net (as one batch, possibly empty). The
        output adds ``features`` [B, N, C, H/4, W/4], every view's features as used.
        """
        b = images.shape[0]
        todo = torch.logical_not(feature_given)
        compute = torch.nonzero(todo).reshape(-1)  # [M]
        reuse = torch.nonzero(feature_given).reshape(-1)  # [K], M + K = N
        computed = self.per_view_features(images.index_select(1, compute), int(images.shape[1]))  # [B, M, C, h, w]
        c, h, w = computed.shape[2], computed.shape[3], computed.shape[4]
        # [B, K, C, h, w]; the Expand lets the default (nothing cached, [1, N, C, 1, 1]) pass as [B, 0, C, h, w]
        cached = cached_features.index_select(1, reuse).expand(b, reuse.shape[0], c, h, w)
        both = torch.cat([computed, cached], 1)
        rank_todo = torch.cumsum(todo.to(torch.int64), 0) - 1
        rank_reuse = torch.cumsum(feature_given.to(torch.int64), 0) - 1
        feats = both.index_select(1, torch.where(feature_given, rank_reuse + compute.shape[0], rank_todo))
        out = self.forward_planes(images, src_rot, src_trans, depth_values, features=feats)
        out["features"] = feats
        return out

    def state_dict_for_checkpoint(self) -> dict:
        """Keys as in the public checkpoints (``volumegate.*``, not ``aggregation.volumegate.*``)."""
        return {k.replace("aggregation.volumegate.", "volumegate."): v for k, v in self.state_dict().items()}

    def load_checkpoint_state(self, state: dict, strict: bool = True):
        mapped = {("aggregation." + k if k.startswith("volumegate.") else k): v for k, v in state.items()}
        return self.load_state_dict(mapped, strict=strict)


def build_model(config: ModelConfig) -> DepthNet:
    return DepthNet(config)
