"""A calibrated scene: views (image file + camera) and each view's ranked sources."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pvamvs.core.camera import Camera


@dataclass
class View:
    """One photo. ``distortion``: OpenCV coefficients (k1, k2, p1, p2[, k3])
    removed when the image is loaded; ``point_ids``: indices into ``Scene.points`` of the sparse
    points the view observes (COLMAP), for its depth range."""

    id: int
    image_path: str
    camera: Camera
    name: str = ""
    distortion: np.ndarray | None = None
    point_ids: np.ndarray | None = None


@dataclass
class Scene:
    """``views`` by id; ``pairs[ref]`` lists source ids, best first (empty
    until view selection when the format has no pair file); ``points`` [M,3]
    world points of a sparse model, if any. A view's ``camera.size`` is the
    image size its K refers to; an image on disk of another size gets K scaled
    to it when it is loaded (:mod:`pvamvs.runtime.pyramid`)."""

    root: str
    views: dict[int, View]
    pairs: dict[int, list[int]]
    format: str = "mvsnet"
    notes: list[str] = field(default_factory=list)
    points: np.ndarray | None = None
    # the view-selection score of each (ref, source), where known: pair.txt's, or the
    # MVSNet score when pairs were selected here
    pair_scores: dict[int, list[tuple[int, float]]] | None = None

    def reference_ids(self) -> list[int]:
        return [v for v in self.pairs if v in self.views]

    def view_name(self, vid: int) -> str:
        return self.views[vid].name or f"{vid:08d}"
