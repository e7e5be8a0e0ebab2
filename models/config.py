"""What a model is: architecture, view count, depth planes per level, cost sign.

Torch-free so that the runtime and export metadata share one definition.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

from pvamvs.core.hypotheses import SAMPLINGS

ARCHS = ("vamvsnet", "vamvsnet-pixel", "vamvsnet-voxel", "mvsnet")
# The sign applied to the regulariser's output before the softmax.
DEFAULT_COST_SIGN = {"vamvsnet": -1, "vamvsnet-pixel": -1, "vamvsnet-voxel": -1, "mvsnet": 1}
# Every plane count (a level's D, a training batch's) is a multiple of this: the
# regulariser halves the depth axis three times.
PLANE_MULTIPLE = 8


def is_plane_count(d: int) -> bool:
    return d > 0 and d % PLANE_MULTIPLE == 0


@dataclass
class ModelConfig:
    """``arch``:
    * ``vamvsnet`` - PVA-MVSNet as released (UNetDS2GN, RegNetUS0GN, aggregation 91).
    * ``vamvsnet-pixel`` / ``vamvsnet-voxel`` - the paper's PA-Net / VA-Net gates.
    * ``mvsnet`` - the MVSNet baseline (FeatureNet, CostRegNet, variance).

    ``depths`` holds D per pyramid level, level 0 (finest) first.
    """

    arch: str = "vamvsnet"
    views: int = 5
    depths: tuple[int, ...] = (192, 192, 192)
    cost_sign: int = -1
    depth_sampling: str = "linear"
    squared_difference: bool = True  # the released code squares (v_i - v_0)
    gate_norm: str = "bn"  # released gate: BatchNorm ("bn") or GroupNorm(1,1) ("gn")
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.arch not in ARCHS:
            raise ValueError(f"unknown architecture {self.arch!r} (choose from {', '.join(ARCHS)})")
        self.depths = tuple(int(d) for d in self.depths)
        if self.cost_sign not in (-1, 1):
            raise ValueError(f"cost sign must be -1 or +1, got {self.cost_sign}")
        if self.views < 2:
            raise ValueError(f"a model needs at least 2 views, got {self.views}")
        for d in self.depths:
            if not is_plane_count(d):
                raise ValueError(f"depth plane count must be a positive multiple of {PLANE_MULTIPLE}, got {d}")
        if self.depth_sampling not in SAMPLINGS:
            raise ValueError(f"depth sampling must be {' or '.join(SAMPLINGS)}, got {self.depth_sampling!r}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["depths"] = list(self.depths)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        known = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
        return cls(**known)
