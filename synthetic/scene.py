"""A whole synthetic scene in memory: cameras with depth ranges, images, exact depths, pairs.

``render_scene(seed, ...)`` is a pure function of its arguments: the same
seed gives the same bytes. Random streams are keyed by (seed, purpose, view)
so that, e.g., view 3's noise does not depend on how many views came before.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pvamvs.core.camera import Camera
from pvamvs.synthetic.composition import MIXES, SceneContent, compose_scene
from pvamvs.synthetic.pairs import pair_lists, view_scores
from pvamvs.synthetic.render import random_look, render_view
from pvamvs.synthetic.rigs import RIGS, Rig, make_rig

# Purposes of the random streams (the second element of each stream's key).
SCENE_STREAM, VIEW_STREAM, RIG_STREAM = 0, 1, 2


@dataclass
class RenderedScene:
    seed: int
    rig: str
    mix: str
    size: tuple[int, int]  # (width, height)
    cameras: list[Camera]  # depth_min/interval/num/max filled in
    images: list[list[np.ndarray]]  # [view][light] uint8 RGB [h,w,3]
    depths: list[np.ndarray]  # [view] float32 [h,w], 0 = no surface
    pairs: dict[int, list[tuple[int, float]]]
    content: SceneContent = field(repr=False)
    camera: str = "default"

    def params(self) -> dict:
        # keys only where they differ from the default, so older scenes' scene.json stays as it was
        extra = ({} if self.camera == "default" else {"camera": self.camera}) | ({"void": True} if self.content.void else {})
        return {
            "seed": self.seed,
            "rig": self.rig,
            "mix": self.mix,
            "size": list(self.size),
            "views": len(self.cameras),
            "lights": len(self.images[0]) if self.images else 0,
            "objects": self.content.n_objects,
        } | extra


def depth_range(depths: list[np.ndarray], margin: float) -> tuple[float, float]:
    valid = np.concatenate([d[d > 0] for d in depths]) if depths else np.zeros(0)
    if valid.size == 0:
        raise ValueError("no surface is visible in any view")
    return float(valid.min()) * (1 - margin), float(valid.max()) * (1 + margin)


def with_range(cam: Camera, dmin: float, dmax: float, depth_num: int) -> Camera:
    return Camera(cam.K, cam.extrinsic, dmin, (dmax - dmin) / depth_num, depth_num, dmax, cam.size)


def render_scene(
    seed: int,
    n_views: int = 10,
    size: tuple[int, int] = (320, 256),
    rig: str | Rig = "arc",
    mix: str = "train",
    depth_num: int = 48,
    heterogeneity: float = 1.0,
    noise: bool = True,
    n_lights: int = 1,
    ss: int = 2,
    depth_margin: float = 0.03,
    max_sources: int = 10,
    camera: str = "default",
) -> RenderedScene:
    """Render ``n_views`` views of scene ``seed``.

    ``rig`` is a rig name (``arc``, ``walk``; cameras drawn from the seed) or
    a :class:`Rig` shared by several scenes (the DTU layout). Each view's
    depth line spans its own visible depths widened by ``depth_margin``, in
    ``depth_num`` intervals. ``n_lights`` > 1 renders each view under that
    many lighting/exposure conditions (DTU has 7). ``camera`` is how each
    view is photographed (:data:`pvamvs.synthetic.render.CAMERAS`).
    """
    if mix not in MIXES:
        raise ValueError(f"unknown object mix {mix!r} (choose from {', '.join(MIXES)})")
    w, h = (int(v) for v in size)
    if w < 8 or h < 8:
        raise ValueError(f"image size {w}x{h} is too small")
    if n_views < 2:
        raise ValueError(f"a scene needs at least 2 views, got {n_views}")
    rng = np.random.default_rng([seed, SCENE_STREAM])
    if isinstance(rig, str):
        if rig not in RIGS:
            raise ValueError(f"unknown rig {rig!r} (choose from {', '.join(RIGS)})")
        rig_obj = make_rig(rig, np.random.default_rng([seed, RIG_STREAM]), n_views, (w, h))
    else:
        rig_obj = rig
        n_views = len(rig.cameras)
    content = compose_scene(rng, rig_obj, MIXES[mix])
    depths, images = [], []
    for i, cam in enumerate(rig_obj.cameras):
        vrng = np.random.default_rng([seed, VIEW_STREAM, i])
        looks = [random_look(vrng, heterogeneity, noise, camera) for _ in range(n_lights)]
        depth, imgs = render_view(content, cam, (w, h), looks, vrng, ss)
        depths.append(depth)
        images.append(imgs)
    cams = []
    for cam, d in zip(rig_obj.cameras, depths):
        dmin, dmax = depth_range([d], depth_margin)
        cams.append(with_range(cam, dmin, dmax, depth_num))
    pairs = pair_lists(view_scores(rig_obj.cameras, depths), max_sources)
    return RenderedScene(seed, rig_obj.kind, mix, (w, h), cams, images, depths, pairs, content, camera)
