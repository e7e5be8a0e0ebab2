"""The options of a whole run, declared once (defaults, flag names, rules): the
commands build their flags from these fields (:mod:`pvamvs.core.options`).

Importing this module loads no onnxruntime, so a command's ``--help`` and its
argument errors are quick.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from pvamvs.core.cli_support import available_cpus
from pvamvs.core.hypotheses import SAMPLINGS
from pvamvs.core.options import FINITE, NONNEG, NONNEG_INT, POSITIVE, POSITIVE_INT, Rule, SizeRule, check_options, option
from pvamvs.core.source_choice import MIN_SOURCE_SCORE
from pvamvs.fusion.filter_fuse import FusionOptions
from pvamvs.fusion.mmp import MMPOptions
from pvamvs.synthetic.composition import MIXES
from pvamvs.synthetic.rigs import RIGS

if TYPE_CHECKING:
    from pvamvs.runtime.onnx_model import DepthModel


@dataclass
class InferOptions:
    levels: int = option(3, "pyramid levels, downsampling 2, aggregated by MMP", POSITIVE_INT)
    depth_sampling: str | None = option(None, "hypothesis sampling (default: the model's)", choices=SAMPLINGS)
    interval_scale: float = option(1.0, "MVSNet interval scale: interval = file interval * S", POSITIVE)
    max_size: int | None = option(None, "cap the longest image side (pixels) before the network", Rule(int, 32))
    min_source_score: float = option(MIN_SOURCE_SCORE, "use only sources whose view-selection score is at least this fraction of the view's best "
                                     "(the rest repeated to fill N-1; 0: the first N-1, as the public code)", NONNEG)
    orient: str = option("auto", "turn views in quarter turns so that the scene's up (from the cameras) is up in the image "
                         "before the network, maps turned back exactly (auto), or run them as they are (none)", choices=("auto", "none"))
    overwrite: bool = option(False, "replace outputs that already exist")
    previews: bool = option(True, "write OUT/preview/*.png", cli=False)

    def __post_init__(self) -> None:
        check_options(self)


# The fusion flags a whole run offers; the rest of FusionOptions is pva-fuse's.
RUN_FUSION_FIELDS = ("min_views", "reproj", "rel_depth", "max_sources")
RUN_MMP_FIELDS = ("eps_low", "eps_high")


@dataclass
class ReconstructOptions:
    """Everything a whole run takes, with the defaults ``pva-infer`` shows.

    ``conf`` None: the model's calibrated threshold (``pva.fusion_conf``), else
    ``FusionOptions.conf``. ``threads`` 0: one per CPU, for the network and fusion.
    ``fusion.conf`` and ``fusion.workers`` are replaced by those two.
    """

    infer: InferOptions = field(default_factory=InferOptions)
    fusion: FusionOptions = field(default_factory=FusionOptions)
    mmp: MMPOptions = field(default_factory=MMPOptions)
    fuse: bool = True
    conf: float | None = option(None, "photometric threshold: keep confidence > this (default: the model's calibrated value, else 0.9)", FINITE)
    threads: int = option(0, "network and fusion threads (0: one per CPU)", NONNEG_INT)
    report: bool = option(True, "write OUT/report.html: the cloud in 3D, each view's maps, the summary", cli=False)

    def __post_init__(self) -> None:
        check_options(self)

    def resolved(self, model: "DepthModel") -> tuple[FusionOptions, MMPOptions]:
        """The fusion and MMP options this run uses with ``model``: its threshold
        (MMP's thresholds from it unless given), the thread count, and MMP's
        geometric checks equal to fusion's."""
        fusion = dataclasses.replace(
            self.fusion,
            conf=model.info.photometric_threshold(self.conf, FusionOptions.conf),
            workers=self.threads or available_cpus(),
        )
        shared = {k: getattr(fusion, k) for k in RUN_FUSION_FIELDS}
        return fusion, dataclasses.replace(self.mmp.for_threshold(fusion.conf), **shared)


DEMO_SEED = 100100  # seeds >= 100000 are never used for training (training/README.md)


@dataclass
class DemoOptions:
    seed: int = option(DEMO_SEED, f"scene seed (default {DEMO_SEED}; keep >= 100000)", Rule(int, 0))
    views: int = option(10, "views in the scene", Rule(int, 3))
    size: tuple[int, int] = option((320, 256), "image size WxH", SizeRule(64))
    mix: str = option("demo", "object mix of the scene (none of them is seen in training at seeds >= 100000)", choices=sorted(MIXES))
    rig: str = option("arc", "camera rig: object-centred arc (DTU-like) or ring, or a walk-through", choices=RIGS)
    overwrite: bool = option(False, "replace an earlier demo in the output folder")
    report: bool = option(True, "write OUT/report.html", cli=False)

    def __post_init__(self) -> None:
        check_options(self)


@dataclass
class ClusterOptions:
    """Where and with how many workers ``pva-infer --ray`` runs."""

    address: str | None = option(None, "Ray cluster: an address, 'auto' (a running cluster), 'local' (start one here), or None (ray.init's default)", cli=False)
    workers: int = option(0, "Ray workers, each holding the model (0: as many as the cluster's GPUs, else CPUs / --cpus-per-worker)", NONNEG_INT)
    cpus_per_worker: int = option(1, "CPUs each Ray worker asks for (its onnxruntime threads) when it runs on CPU", POSITIVE_INT)

    def __post_init__(self) -> None:
        check_options(self)
