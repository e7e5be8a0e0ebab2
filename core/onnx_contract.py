"""The contract between an exported ONNX model and the runtime.

Graph (one pyramid level; run once per level with that level's images):

inputs
  ``images``        float32 [B, N, 3, H, W]  RGB in [0, 1]; view 0 is the reference
  ``src_rot``       float32 [B, N-1, 3, 3]   rotation of ``P_src @ inv(P_ref)``
  ``src_trans``     float32 [B, N-1, 3]      translation of the same
  ``depth_values``  float32 [B, D]           depth hypotheses of the reference
outputs
  ``depth``         float32 [B, H/4, W/4]    soft-argmin depth
  ``confidence``    float32 [B, H/4, W/4]    probability mass of 4 planes around it

``P = [[K_f @ [R|t]], [0 0 0 1]]`` with ``K_f`` the image K whose first two rows
are divided by 4 (feature resolution). H and W must be multiples of 32.

Format 2 adds a feature cache, so that a scene computes each image's features
once per level rather than once per reference view that uses it; a caller that
feeds only the four inputs above gets format 1's behaviour:

inputs (optional: both have defaults, "nothing cached")
  ``cached_features`` float32 [B, N, 32, H/4, W/4]  features of views computed before
  ``feature_given``   bool [N]                       which of them to use (others are computed)
output
  ``features``        float32 [B, N, 32, H/4, W/4]  every view's features, as used

metadata_props: ``pva.arch``, ``pva.views``, ``pva.depths`` (comma-separated,
level 0 first), ``pva.cost_sign``, ``pva.depth_sampling``, ``pva.format``,
``pva.source_sha256``, ``pva.graph`` ("planes" or "reference", see
:func:`companion_path`), ``pva.precision`` (only in fp16 files: "fp16"); optional ``pva.fusion_conf``: the photometric threshold
(fusion keeps confidence > it) calibrated for this model's confidence, used
when the user gives none (a model trained at another D, or differently, puts
a different share of its probability mass in the 4 planes around its estimate,
so one fixed threshold does not suit every model).
"""
from __future__ import annotations

from dataclasses import dataclass

FORMAT_VERSION = 2  # the newest format this runtime reads (it reads 1 and 2)
FEATURE_CACHE_FORMAT = 2
INPUTS = ("images", "src_rot", "src_trans", "depth_values")
OUTPUTS = ("depth", "confidence")
# format 2: optional feature-cache inputs (with defaults) and an extra output
CACHED_FEATURES = "cached_features"
FEATURE_GIVEN = "feature_given"
FEATURES = "features"
FEATURE_STRIDE = 4
SIZE_MULTIPLE = 32
REQUIRED_KEYS = ("pva.arch", "pva.views", "pva.depths", "pva.cost_sign", "pva.depth_sampling", "pva.format")


GRAPHS = ("planes", "reference")  # pva.graph: the formulation a file holds


def companion_path(path: str, graph: str) -> str:
    """Where a model's other formulation lies (``pva-export --graph both``):
    ``NAME.onnx`` holds the planes graph, ``NAME.reference.onnx`` the reference one."""
    stem = path[:-5] if path.endswith(".onnx") else path
    if stem.endswith(".reference"):
        stem = stem[: -len(".reference")]
    return stem + (".reference.onnx" if graph == "reference" else ".onnx")


def check_fusion_conf(value, name: str = "fusion_conf") -> float:
    """``value`` as a photometric threshold, a number in [0, 1); ValueError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value < 1.0:
        raise ValueError(f"{name} must be in [0, 1), got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ModelInfo:
    arch: str
    views: int
    depths: tuple[int, ...]
    cost_sign: int
    depth_sampling: str
    format: int
    source_sha256: str = ""
    fusion_conf: float | None = None

    def to_metadata(self) -> dict[str, str]:
        extra = {} if self.fusion_conf is None else {"pva.fusion_conf": repr(float(self.fusion_conf))}
        return {
            "pva.arch": self.arch,
            "pva.views": str(self.views),
            "pva.depths": ",".join(str(d) for d in self.depths),
            "pva.cost_sign": str(self.cost_sign),
            "pva.depth_sampling": self.depth_sampling,
            "pva.format": str(self.format),
            "pva.source_sha256": self.source_sha256,
            **extra,
        }

    @classmethod
    def from_metadata(cls, meta: dict[str, str]) -> "ModelInfo":
        """Parse metadata; raises ValueError naming the missing or bad key."""
        missing = [k for k in REQUIRED_KEYS if k not in meta]
        if missing:
            raise ValueError(f"not a pvamvsnet model: metadata lacks {', '.join(missing)}")
        try:
            info = cls(
                arch=meta["pva.arch"],
                views=int(meta["pva.views"]),
                depths=tuple(int(d) for d in meta["pva.depths"].split(",")),
                cost_sign=int(meta["pva.cost_sign"]),
                depth_sampling=meta["pva.depth_sampling"],
                format=int(meta["pva.format"]),
                source_sha256=meta.get("pva.source_sha256", ""),
                fusion_conf=float(meta["pva.fusion_conf"]) if "pva.fusion_conf" in meta else None,
            )
        except ValueError:
            raise ValueError("bad pva.* metadata (non-integer views, depths, cost sign or format, or non-numeric fusion_conf)") from None
        if info.fusion_conf is not None:
            check_fusion_conf(info.fusion_conf, "pva.fusion_conf")
        if info.format > FORMAT_VERSION:
            raise ValueError(f"model format {info.format} is newer than this runtime's ({FORMAT_VERSION}); upgrade pvamvsnet")
        if info.views < 2 or not info.depths or min(info.depths) <= 0:
            raise ValueError(f"bad pva.* metadata: views {info.views}, depths {info.depths}")
        return info

    def photometric_threshold(self, given: float | None, default: float) -> float:
        """The fusion threshold: the user's (``given``), else this model's, else ``default``."""
        if given is not None:
            return given
        return default if self.fusion_conf is None else self.fusion_conf

    def depth_at(self, level: int) -> int:
        """D for a pyramid level; the last value repeats for deeper levels."""
        return self.depths[min(level, len(self.depths) - 1)]


def check_graph_shapes(info: ModelInfo, shapes: dict[str, list]) -> None:
    """The graph's input shapes (onnxruntime's: ints, or names for free dimensions)
    agree with its ``pva.*`` metadata; ValueError names the first mismatch."""

    def dim(name: str, axis: int):
        shape = shapes.get(name)
        return shape[axis] if shape is not None and len(shape) > axis else None

    n = dim("images", 1)
    if isinstance(n, int) and n != info.views:
        raise ValueError(f"pva.views says {info.views} but the graph takes {n} views (input images is {shapes['images']})")
    src = dim("src_rot", 1)
    if isinstance(src, int) and src != info.views - 1:
        raise ValueError(f"pva.views says {info.views} but the graph takes {src} source rotations (N-1)")
    d = dim("depth_values", 1)
    if isinstance(d, int) and set(info.depths) != {d}:
        raise ValueError(f"pva.depths says {','.join(map(str, info.depths))} but the graph takes D={d} depth values")
