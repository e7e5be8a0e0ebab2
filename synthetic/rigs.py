"""Camera rigs: DTU-like object-centred arcs, rings around one object, and walk-throughs.

A rig is a list of cameras (``pvamvs.core.camera.Camera``: K in image
pixels, world->camera extrinsic with x right, y down, z forward; world z up)
and the ground region the cameras look at, where the scene puts its objects.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pvamvs.core.camera import Camera

RIGS = ("arc", "walk", "ring")


@dataclass
class Rig:
    cameras: list[Camera]
    region_center: np.ndarray  # [3], on the ground (z = 0)
    region_radius: float
    kind: str


def look_at(center: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """World->camera 4x4 for a camera at ``center`` looking at ``target``, world z up."""
    z = np.asarray(target, np.float64) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:  # looking straight down: any horizontal x will do
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    E = np.eye(4)
    E[:3, :3] = np.stack([x, y, z])
    E[:3, 3] = -E[:3, :3] @ center
    return E


def intrinsics(rng: np.random.Generator, size: tuple[int, int], focal_range=(1.0, 1.5)) -> np.ndarray:
    """Square pixels, focal = width x U(focal_range), principal point near the centre."""
    w, h = size
    f = w * rng.uniform(*focal_range)
    cx = w / 2 + rng.uniform(-0.02, 0.02) * w
    cy = h / 2 + rng.uniform(-0.02, 0.02) * h
    return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def arc_rig(rng: np.random.Generator, n_views: int, size: tuple[int, int]) -> Rig:
    """Rows of cameras on arcs around an object region, looking at it from above (as DTU)."""
    K = intrinsics(rng, size)
    radius = rng.uniform(0.8, 1.2)
    target = np.array([0.0, 0.0, rng.uniform(0.15, 0.4)])
    rows = max(1, int(round(np.sqrt(n_views / 4.0))))
    per_row = -(-n_views // rows)
    az_step = np.radians(rng.uniform(9.0, 16.0))
    el0 = np.radians(rng.uniform(28.0, 40.0))
    el_step = np.radians(rng.uniform(8.0, 14.0))
    az0 = rng.uniform(0, 2 * np.pi)
    cams = []
    for i in range(n_views):
        row, col = divmod(i, per_row)
        # Alternate sweep direction per row, as a person walking the rows would.
        col = col if row % 2 == 0 else per_row - 1 - col
        az = az0 + (col - (per_row - 1) / 2) * az_step + rng.normal(0, 0.01)
        el = el0 + row * el_step + rng.normal(0, 0.01)
        dist = rng.uniform(2.8, 3.6) * radius
        center = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        aim = target + rng.normal(0, 0.05 * radius, 3)
        cams.append(Camera(K, look_at(center, aim, rng.normal(0, np.radians(2.0))), size=size))
    return Rig(cams, np.array([0.0, 0.0, 0.0]), radius, "arc")


def walk_rig(rng: np.random.Generator, n_views: int, size: tuple[int, int]) -> Rig:
    """A camera carried along a gently curving path, looking ahead and to one side."""
    K = intrinsics(rng, size, (0.8, 1.2))
    heading = rng.uniform(0, 2 * np.pi)
    turn = rng.normal(0, np.radians(1.5))  # per step
    step = rng.uniform(0.08, 0.18)
    height = rng.uniform(0.8, 1.6)
    side = rng.choice([-1.0, 1.0]) * np.radians(rng.uniform(25.0, 80.0))
    pitch = np.radians(rng.uniform(12.0, 28.0))
    look_dist = rng.uniform(2.2, 3.2)
    pos = np.array([0.0, 0.0, height])
    centers, yaws = [], []
    for _ in range(n_views):
        centers.append(pos.copy())
        yaws.append(heading + side)
        pos = pos + step * np.array([np.cos(heading), np.sin(heading), 0.0])
        pos[2] = height + rng.normal(0, 0.01)
        heading += turn
    mid = len(centers) // 2
    cams = []
    for c, yaw in zip(centers, yaws):
        fwd = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), -np.sin(pitch)])
        cams.append(Camera(K, look_at(c, c + fwd, rng.normal(0, np.radians(1.5))), size=size))
    yaw = yaws[mid]
    ahead = centers[mid] + look_dist * np.array([np.cos(yaw), np.sin(yaw), 0.0])
    ahead[2] = 0.0
    return Rig(cams, ahead, rng.uniform(1.0, 1.5), "walk")


def ring_rig(rng: np.random.Generator, n_views: int, size: tuple[int, int]) -> Rig:
    """Object-centred rings as in hand-held or turntable captures of one object:
    one to three rings at elevations from 8 to 75 degrees (large changes
    between rings), each an arc of 10-25 degree steps at its own distance,
    and some rings taken upside down (camera rolled by 180 degrees, as in
    the top ring of the Middlebury temple captures)."""
    K = intrinsics(rng, size, (0.9, 1.4))
    radius = rng.uniform(0.8, 1.2)
    target = np.array([0.0, 0.0, rng.uniform(0.15, 0.4)])
    n_rings = max(1, min(n_views // 3, int(rng.integers(1, 4))))
    els = np.sort(rng.uniform(np.radians(8.0), np.radians(75.0), n_rings))
    for k in range(1, n_rings):  # rings at least 15 degrees apart
        els[k] = max(els[k], els[k - 1] + np.radians(15.0))
    counts = [n_views // n_rings + (1 if k < n_views % n_rings else 0) for k in range(n_rings)]
    az_centre = rng.uniform(0, 2 * np.pi)
    cams = []
    for el, count in zip(els, counts):
        az_step = np.radians(rng.uniform(10.0, 25.0))
        az0 = az_centre + rng.normal(0, np.radians(10.0))
        dist = rng.uniform(2.6, 3.8) * radius
        flipped = rng.random() < 0.35
        for j in range(count):
            az = az0 + (j - (count - 1) / 2) * az_step + rng.normal(0, 0.01)
            e = el + rng.normal(0, 0.02)
            center = target + dist * np.array([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.sin(e)])
            aim = target + rng.normal(0, 0.04 * radius, 3)
            roll = rng.normal(0, np.radians(3.0)) + (np.pi if flipped else 0.0)
            cams.append(Camera(K, look_at(center, aim, roll), size=size))
    return Rig(cams, np.array([0.0, 0.0, 0.0]), radius, "ring")


def make_rig(kind: str, rng: np.random.Generator, n_views: int, size: tuple[int, int]) -> Rig:
    if kind == "arc":
        return arc_rig(rng, n_views, size)
    if kind == "walk":
        return walk_rig(rng, n_views, size)
    if kind == "ring":
        return ring_rig(rng, n_views, size)
    raise ValueError(f"unknown rig {kind!r} (choose from {', '.join(RIGS)})")
