"""The depth network: N images + relative cameras + hypotheses -> depth, confidence."""
from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from pvamvs.models.aggregation import GatedAggregation, PixelGate, ReleasedVoxelGate, VarianceAggregation, VoxelGate
from pvamvs.models.chunk_scan import StreamConv, assemble, initial_states, stream_step
from pvamvs.models.config import ModelConfig
from pvamvs.models.features import FeatureNet, UNetDS2GN
from pvamvs.models.heads import photometric_confidence, soft_argmin
from pvamvs.models.layers import ChunkOrder, StreamedParts, active_formulation, stream_conv
from pvamvs.models.regularization import CostRegNet, RegNetUS0GN
from pvamvs.models.traced_loops import traced_loop, traced_scan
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
        # Set by the exporter to a list while it traces: loops (the chunk
        # stream, the feature net over views) are then kept as ONNX Scan/Loop
        # (pvamvs.models.traced_loops); None unrolls them.
        self.traced_loops: list | None = None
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
                dk = dv.shape[1] if d1 is None else d1 - d0
                yield self._chunk_volume(ref, srcs, rot, trans, dv, num_src, dk, d1 is not None and self.warp_per_plane)

        gain = self.aggregation.batched_gain(num_src)
        planes = d if isinstance(d, int) else None
        stream = chunks()
        if self.traced_loops is not None and len(bounds) > 1 and isinstance(d, int) and d % step == 0:
            stream = self._scanned_stream(ref, srcs, rot, trans, depth_values, num_src, step, d, gain)
        cost = self.cost_regularization.forward_planes(stream, gain, planes, order, self.traced_loops) * float(self.config.cost_sign)
        # softmax over D spelled out: onnxruntime's Softmax on a non-last axis transposes twice
        e = torch.exp(cost - cost.amax(dim=1, keepdim=True))
        prob = e / e.sum(dim=1, keepdim=True)
        return {
            "depth": soft_argmin(prob, depth_values),
            "confidence": photometric_confidence(prob),
            "prob": prob,
        }

    def _chunk_volume(self, ref, srcs, rot, trans, dv, num_src: int, dk, per_plane: bool) -> torch.Tensor:
        """The aggregated cost of the planes ``dv`` [B, Dk], depth-major [B, Dk, C, h, w]
        (divided by the aggregation's gain). ``srcs``/``rot``/``trans``: all
        sources as one batch [S*B, ...]. ``per_plane``: warp and aggregate one
        plane at a time (onnxruntime's GridSample is ~25% faster per sample on one
        plane's grid, and the warped features are aggregated while in cache)."""
        b, c, h, w = ref.shape
        dv = dv.unsqueeze(0).expand(num_src, b, dk).reshape(num_src * b, dk)
        grid = sweep_grid(rot, trans, dv, h, w, ref)
        if not per_plane:
            warped = warp_planes(srcs, grid).view(num_src, b, c, dk, h, w)
            return self.aggregation.forward_batched(ref, warped, num_src).transpose(1, 2)
        grid = grid.view(num_src * b, dk, h, w, 2)
        planes_k = []
        for k in range(dk):
            warped = warp_planes(srcs, grid[:, k]).view(num_src, b, c, h, w)
            planes_k.append(self.aggregation.forward_batched(ref, warped, num_src))
        return torch.stack(planes_k, 1)  # stacked depth-major: no transpose of the chunk

    def _scanned_stream(self, ref, srcs, rot, trans, depth_values, num_src: int, dk: int, d: int, gain: float) -> StreamedParts:
        """The chunk stream as one traced Scan over the D/Dk chunks (see
        :mod:`pvamvs.models.chunk_scan`): the exported graph's size does not grow with D."""
        convs = [StreamConv(*stream_conv(blk, gain)) for blk in self.cost_regularization.streamed_blocks()]
        per_plane = self.warp_per_plane

        def step(states, dv, ref_, srcs_, rot_, trans_):
            return stream_step(convs, states, self._chunk_volume(ref_, srcs_, rot_, trans_, dv, num_src, dk, per_plane))

        b, _, h, w = ref.shape
        init = initial_states(convs, b, dk, h, w, ref)
        out = traced_scan(self.traced_loops, step, depth_values.reshape(b, d // dk, dk), [ref, srcs, rot, trans], init, len(convs))
        return StreamedParts(assemble(convs, out[:len(init)], out[len(init):], b, dk, h, w, d))

    def forward_cached(self, images, src_rot, src_trans, depth_values, cached_features, feature_given) -> dict[str, torch.Tensor]:
        """:meth:`forward_planes` with a feature cache (the format-2 graph).

        Views i with ``feature_given[i]`` take ``cached_features[:, i]``; only the
        others go through the feature net (as one batch, possibly empty). The
        output adds ``features`` [B, N, C, H/4, W/4], every view's features as used.
        """
        b = images.shape[0]
        todo = torch.logical_not(feature_given)
        compute = torch.nonzero(todo).reshape(-1)  # [M]
        if self.traced_loops is not None:
            feats = self._looped_features(images, compute, cached_features)
            out = self.forward_planes(images, src_rot, src_trans, depth_values, features=feats)
            out["features"] = feats
            return out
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

    def _looped_features(self, images, compute, cached_features) -> torch.Tensor:
        """Every view's features [B, N, C, H/4, W/4]: the cached ones, and the
        views ``compute`` [M] (M may be 0) through the feature net one at a time
        (one image's full-resolution activations alive at a time), as one traced
        Loop whose state is the features so far."""
        b, n = images.shape[0], int(images.shape[1])
        # the default cache [1, N, C, 1, 1] broadcasts to the feature size
        start = cached_features.expand(b, n, cached_features.shape[2], images.shape[3] // 4, images.shape[4] // 4)

        def step(j, states, images_, compute_):
            jj = j.reshape(1)
            f = self.features(images_.index_select(1, compute_.index_select(0, jj)))  # [B, 1, C, h, w]
            slot = torch.arange(n, dtype=compute_.dtype).view(1, n, 1, 1, 1) == compute_.index_select(0, jj).view(1, 1, 1, 1, 1)
            return [torch.where(slot, f, states[0])]

        (feats,) = traced_loop(self.traced_loops, step, compute, [images, compute], [start])
        return feats

    def state_dict_for_checkpoint(self) -> dict:
        """Keys as in the public checkpoints (``volumegate.*``, not ``aggregation.volumegate.*``)."""
        return {k.replace("aggregation.volumegate.", "volumegate."): v for k, v in self.state_dict().items()}

    def load_checkpoint_state(self, state: dict, strict: bool = True):
        mapped = {("aggregation." + k if k.startswith("volumegate.") else k): v for k, v in state.items()}
        return self.load_state_dict(mapped, strict=strict)


def build_model(config: ModelConfig) -> DepthNet:
    return DepthNet(config)
