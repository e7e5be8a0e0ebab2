"""A calibrated scene: views (image file + camera) and each view's ranked sources."""
from __future__ import annotations

import os
from dataclasses import dataclass, field

from .camera import Camera


@dataclass
class View:
    id: int
    image_path: str
    camera: Camera


@dataclass
class Scene:
    """``views`` by id; ``pairs[ref]`` lists source ids, best first."""

    root: str
    views: dict[int, View]
    pairs: dict[int, list[int]]
    format: str = "mvsnet"
    notes: list[str] = field(default_factory=list)

    def reference_ids(self) -> list[int]:
        return [v for v in self.pairs if v in self.views]
