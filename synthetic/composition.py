"""What is in a scene: textured objects on a textured ground inside a textured room.

``compose_scene(rng, rig, mix)`` places ``mix.count`` objects (kinds drawn by
``mix.weights``) in the rig's region, some resting on the ground, some
floating, overlapping each other in depth so views see occlusions; keeps them
clear of every camera; and encloses everything in a room so that every ray
hits something (depth is defined at every pixel).

Mixes (``MIXES``): ``train`` for the training seeds; ``holdout`` (other
proportions, counts and sizes, more floating and thin objects) for validation
on object mixes the model never saw; ``demo`` a tidy, varied one;
``plaster`` closer to real captures of one object: a few objects clustered
at the centre, most of them weakly textured (plaster, paint, matte
plastic: shading does the work), and in most scenes a dark background;
``studio`` the plaster objects on a black void without depth (nothing behind
the subject, as in a studio capture), ``backdrop`` the same void as a lit
dark-grey cloth with folds, the backdrop a real capture has, and ``backdrop_streaked``
that cloth with the streaks of its pile; ``photo`` the training mix with half of its
textures cut from photographs (``synthetic.photo_textures``).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pvamvs.synthetic.photo_textures import load_photos, photo_texture
from pvamvs.synthetic.primitives import KINDS, Ground, Primitive, Room, rotation_zyx
from pvamvs.synthetic.rigs import Rig
from pvamvs.synthetic.textures import TEXTURE_SIZE, Texture, cloth_texture, dark_texture, plain_texture, random_texture, streaked_cloth_texture, void_texture

# primitives[:BACKGROUND] of a scene are its ground and its room; the objects follow
BACKGROUND = 2


@dataclass(frozen=True)
class ObjectMix:
    name: str
    weights: tuple[tuple[str, float], ...]
    count: tuple[int, int]  # inclusive
    size: tuple[float, float]  # half extent, in units of the region radius
    float_prob: float
    tilt_prob: float
    specular: tuple[float, float]
    plain_prob: float = 0.0  # share of objects with a weakly textured material
    dark_prob: float = 0.0  # share of scenes with a dark ground and room
    void_prob: float = 0.0  # share of the other (not dark) scenes whose ground and room are a black void without depth
    centred: bool = False  # objects clustered at the region's centre (one subject)
    # "black": near black; "cloth": a backdrop cloth from black to dark grey, with folds;
    # "streaked_cloth": the same cloth with the streaks of its pile, greys from 3 to 22%
    void_look: Literal["black", "cloth", "streaked_cloth"] = "black"
    # share of the procedurally textured surfaces (objects, a lit ground and room) that
    # take a photographic texture instead (synthetic.photo_textures: the photos extra)
    photo_prob: float = 0.0


MIXES = {
    "train": ObjectMix("train", (("box", 0.45), ("ellipsoid", 0.3), ("cylinder", 0.25)), (4, 9), (0.12, 0.42), 0.25, 0.3, (0.0, 0.25)),
    "holdout": ObjectMix("holdout", (("box", 0.2), ("ellipsoid", 0.2), ("cylinder", 0.6)), (8, 13), (0.07, 0.3), 0.45, 0.6, (0.0, 0.4)),
    "demo": ObjectMix("demo", (("box", 0.35), ("ellipsoid", 0.35), ("cylinder", 0.3)), (6, 8), (0.15, 0.35), 0.2, 0.3, (0.05, 0.2)),
    "plaster": ObjectMix("plaster", (("box", 0.25), ("ellipsoid", 0.4), ("cylinder", 0.35)), (3, 8), (0.12, 0.45), 0.2, 0.35, (0.0, 0.1),
                         plain_prob=0.75, dark_prob=0.6, centred=True),
}
# a studio capture: the plaster mix on a black void (no surface behind the objects) in 70%
# of the scenes, a dark room in the rest
MIXES["studio"] = dataclasses.replace(MIXES["plaster"], name="studio", dark_prob=0.3, void_prob=1.0)
# the studio's void as the backdrop cloth a real capture has: lit near the subject, dark
# grey with folds and a weave, still without depth; a dark room with depth in 15%
MIXES["backdrop"] = dataclasses.replace(MIXES["studio"], name="backdrop", dark_prob=0.15, void_look="cloth")
# the backdrop's rigs (same seeds) with the cloth's pile streaked
MIXES["backdrop_streaked"] = dataclasses.replace(MIXES["backdrop"], name="backdrop_streaked", void_look="streaked_cloth")
# the training mix with half of its textures photographic
MIXES["photo"] = dataclasses.replace(MIXES["train"], name="photo", photo_prob=0.5)
# how a mix's void_look draws the void's texture
VOID_LOOKS = {"black": void_texture, "cloth": cloth_texture, "streaked_cloth": streaked_cloth_texture}
# Weakly textured materials of the plain objects and their odds.
MATERIAL_ODDS = (("plaster", 0.5), ("paint", 0.3), ("plastic", 0.2))


@dataclass
class SceneContent:
    """``primitives[0]`` is the ground, ``[1]`` the room, the rest are objects.

    ``void``: the ground and the room stand for a black void (a studio's black
    cloth, the night sky): they hide what lies behind them, are near black, and
    have no depth (0) in the ground truth, so the views' depth ranges span the
    objects alone, as a real capture's do.
    """

    primitives: list[Primitive]
    textures: list[Texture]
    light_dir: np.ndarray  # unit vector towards the key light
    n_objects: int
    void: bool = False


def check_mix_inputs(mix: str) -> None:
    """Raise the one-line error of a mix whose inputs are not installed (the ``photo``
    mix without the photographs), before anything is rendered or written."""
    if mix in MIXES and MIXES[mix].photo_prob > 0:
        load_photos()


def _clear_of_cameras(center: np.ndarray, reach: float, cam_centers: np.ndarray, margin: float) -> bool:
    return bool(np.all(np.linalg.norm(cam_centers - center, axis=1) > reach + margin))


def _object(rng: np.random.Generator, mix: ObjectMix, rig: Rig, texture: int) -> Primitive:
    names = [k for k, _ in mix.weights]
    probs = np.array([w for _, w in mix.weights])
    kind = str(rng.choice(names, p=probs / probs.sum()))
    r = rig.region_radius
    half = rng.uniform(*mix.size, 3) * r
    if kind == "cylinder":
        half[1] = half[0]
        half[2] *= rng.uniform(0.8, 2.5)  # cylinders: from discs to columns
    if kind == "ellipsoid" and rng.random() < 0.5:
        half[:] = half[0]  # half of them spheres
    yaw = rng.uniform(0, 2 * np.pi)
    tilted = rng.random() < mix.tilt_prob
    pitch, roll = (rng.normal(0, 0.5, 2) if tilted else (0.0, 0.0))
    rot = rotation_zyx(yaw, pitch, roll)
    # Radial placement with a bias to the centre so that objects overlap in depth.
    ang = rng.uniform(0, 2 * np.pi)
    dist = r * np.sqrt(rng.uniform(0, 1)) * (0.45 if mix.centred else 1.1)
    xy = rig.region_center[:2] + dist * np.array([np.cos(ang), np.sin(ang)])
    # Lowest point of the rotated shape above its centre (exact for boxes, an
    # upper bound for the others): resting objects touch the ground.
    extent_z = float(np.abs(rot[2]) @ half)
    z = extent_z
    if rng.random() < mix.float_prob:
        z += rng.uniform(0.1, 0.9) * r
    elif tilted:
        z *= rng.uniform(0.6, 1.0)  # let tilted shapes sink a little into the ground
    cls = KINDS[kind]
    return cls(
        center=np.array([xy[0], xy[1], z]),
        size=half,
        rotation=rot,
        texture=texture,
        specular=float(rng.uniform(*mix.specular)),
        shininess=float(rng.uniform(8.0, 60.0)),
    )


def compose_scene(rng: np.random.Generator, rig: Rig, mix: ObjectMix) -> SceneContent:
    cam_centers = np.stack([c.center for c in rig.cameras])
    textures: list[Texture] = []
    # drawn only for mixes that have them, so the older mixes keep their scenes
    dark = mix.dark_prob > 0 and rng.random() < mix.dark_prob
    void = mix.void_prob > 0 and not dark and rng.random() < mix.void_prob

    photos = load_photos() if mix.photo_prob > 0 else []

    def add_texture(world_per_tile: float, image: np.ndarray | None = None) -> int:
        if image is None:
            photo = mix.photo_prob > 0 and rng.random() < mix.photo_prob
            image = photo_texture(rng, photos, TEXTURE_SIZE) if photo else random_texture(rng)
        textures.append(Texture(image, TEXTURE_SIZE / world_per_tile))
        return len(textures) - 1

    def background_texture(world_per_tile: float) -> int:
        if void:
            return add_texture(world_per_tile, VOID_LOOKS[mix.void_look](rng))
        return add_texture(world_per_tile, dark_texture(rng) if dark else None)

    r = rig.region_radius
    ground = Ground(center=np.zeros(3), size=np.ones(3), texture=background_texture(rng.uniform(0.6, 3.0) * r), specular=float(rng.uniform(0, 0.1)))
    pts = np.concatenate([cam_centers, rig.region_center[None] + [[r, r, 0], [-r, -r, 0]]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid = (lo + hi) / 2
    half_xy = (hi - lo)[:2] / 2 + rng.uniform(0.6, 1.6, 2) * r
    height = max(hi[2] + rng.uniform(0.8, 2.0) * r, 2.5 * r)
    room = Room(
        center=np.array([mid[0], mid[1], height / 2]),
        size=np.array([half_xy[0], half_xy[1], height / 2]),
        texture=background_texture(rng.uniform(1.0, 4.0) * r),
    )
    objects: list[Primitive] = []
    n = int(rng.integers(mix.count[0], mix.count[1] + 1))
    attempts = 0
    while len(objects) < n and attempts < 20 * n:
        attempts += 1
        obj = _object(rng, mix, rig, texture=-1)
        if not _clear_of_cameras(obj.center, obj.bounding_radius(), cam_centers, 0.4 * r):
            continue
        if mix.plain_prob > 0 and rng.random() < mix.plain_prob:
            names = [k for k, _ in MATERIAL_ODDS]
            odds = np.array([w for _, w in MATERIAL_ODDS])
            image, obj.specular, obj.shininess = plain_texture(rng, str(rng.choice(names, p=odds / odds.sum())))
            obj.texture = add_texture(rng.uniform(0.25, 1.2) * r, image)
        else:
            obj.texture = add_texture(rng.uniform(0.25, 1.2) * r)
        objects.append(obj)
    el = np.radians(rng.uniform(30.0, 75.0))
    az = rng.uniform(0, 2 * np.pi)
    light = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return SceneContent([ground, room, *objects], textures, light, len(objects), void)
