"""Analytic ray-primitive intersection, vectorised over rays.

Every primitive has a pose (``rotation`` local->world, ``center``) and is
intersected in its local frame. ``intersect(o, d)`` takes ray origins [M,3]
(or one [3] shared by all) and directions [M,3] in world space and returns
the ray parameter t [M] of the first hit with t > ``T_MIN`` (inf when none);
with unit-z camera rays (see ``render.camera_rays``) t is the depth.
``normal_local(p_local)`` gives the local outward normal at hit points.

* :class:`Ellipsoid` - semi-axes ``size``.
* :class:`Box` - half extents ``size``.
* :class:`Cylinder` - radius ``size[0]`` (x/y), half height ``size[2]`` along local z, capped.
* :class:`Ground` - the plane z = 0, seen from above.
* :class:`Room` - the inside of a box (walls and ceiling) enclosing the scene.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

T_MIN = 1e-6


def rotation_zyx(yaw: float, pitch: float = 0.0, roll: float = 0.0) -> np.ndarray:
    cz, sz = np.cos(yaw), np.sin(yaw)
    cy, sy = np.cos(pitch), np.sin(pitch)
    cx, sx = np.cos(roll), np.sin(roll)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


@dataclass
class Primitive:
    center: np.ndarray
    size: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    texture: int = 0  # index into the scene's texture list
    specular: float = 0.0
    shininess: float = 20.0

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, np.float64).reshape(3)
        self.size = np.asarray(self.size, np.float64).reshape(3)
        self.rotation = np.asarray(self.rotation, np.float64).reshape(3, 3)

    def to_local(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Row vectors: local = (world - c) @ R, i.e. R^T (world - c).
        return (np.atleast_2d(o) - self.center) @ self.rotation, d @ self.rotation

    def intersect(self, o: np.ndarray, d: np.ndarray, dd: np.ndarray | None = None) -> np.ndarray:
        """``dd`` optionally holds the squared lengths of ``d`` (shared by all primitives)."""
        radius = self.bounding_radius()
        if not np.isfinite(radius):
            lo, ld = self.to_local(o, d)
            return self._intersect_local(lo, ld)
        # Only rays that pass through the bounding sphere are tested exactly:
        # objects cover a small part of the image, so this is most of the speed.
        o2 = np.atleast_2d(o)
        oc = self.center - o2
        dd = np.einsum("ij,ij->i", d, d) if dd is None else dd
        proj = (d @ oc[0]) if o2.shape[0] == 1 else np.einsum("ij,ij->i", d, oc)
        oc2 = (oc[0] @ oc[0]) if o2.shape[0] == 1 else np.einsum("ij,ij->i", oc, oc)
        cand = (oc2 - proj * proj / dd <= radius * radius) & (proj + radius * np.sqrt(dd) > 0)
        sel = np.nonzero(cand)[0]
        t = np.full(d.shape[0], np.inf)
        if sel.size:
            lo, ld = self.to_local(o2 if o2.shape[0] == 1 else o2[sel], d[sel])
            t[sel] = self._intersect_local(lo, ld)
        return t

    def normal_world(self, p_local: np.ndarray) -> np.ndarray:
        return self.normal_local(p_local) @ self.rotation.T

    def bounding_radius(self) -> float:
        return float(np.linalg.norm(self.size))

    def _intersect_local(self, o, d):  # pragma: no cover - abstract
        raise NotImplementedError

    def normal_local(self, p):  # pragma: no cover - abstract
        raise NotImplementedError


def _first_positive(t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """The smaller of the two roots that is > T_MIN (inf if neither)."""
    t0 = np.where(t0 > T_MIN, t0, np.inf)
    t1 = np.where(t1 > T_MIN, t1, np.inf)
    return np.minimum(t0, t1)


class Ellipsoid(Primitive):
    def bounding_radius(self) -> float:
        return float(self.size.max())

    def _intersect_local(self, o, d):
        o = np.broadcast_to(o / self.size, d.shape)
        d = d / self.size
        a = np.einsum("ij,ij->i", d, d)
        b = np.einsum("ij,ij->i", o, d)
        c = np.einsum("ij,ij->i", o, o) - 1.0
        disc = b * b - a * c
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        t = _first_positive((-b - sq) / a, (-b + sq) / a)
        return np.where(ok, t, np.inf)

    def normal_local(self, p):
        n = p / (self.size * self.size)
        return n / np.linalg.norm(n, axis=1, keepdims=True)


def _slabs(o, d, h):
    # A zero direction component becomes a tiny one: its slab is then
    # (-huge, +huge) inside and (huge, huge) outside, with no NaN from 0 * inf.
    inv = 1.0 / np.where(d == 0, 1e-300, d)
    t1 = (-h - o) * inv
    t2 = (h - o) * inv
    tnear = np.minimum(t1, t2).max(axis=1)
    tfar = np.maximum(t1, t2).min(axis=1)
    return tnear, tfar


def _box_normal(p, h):
    q = np.abs(p) / h
    axis = np.argmax(q, axis=1)
    n = np.zeros_like(p)
    rows = np.arange(p.shape[0])
    n[rows, axis] = np.sign(p[rows, axis])
    return n


class Box(Primitive):
    def _intersect_local(self, o, d):
        tnear, tfar = _slabs(o, d, self.size)
        hit = (tfar >= tnear) & (tfar > T_MIN)
        t = np.where(tnear > T_MIN, tnear, tfar)
        return np.where(hit, t, np.inf)

    def normal_local(self, p):
        return _box_normal(p, self.size)


class Cylinder(Primitive):
    def bounding_radius(self) -> float:
        return float(np.hypot(self.size[0], self.size[2]))

    def _intersect_local(self, o, d):
        r, hz = self.size[0], self.size[2]
        o = np.broadcast_to(o, d.shape)
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1]
        c = o[:, 0] ** 2 + o[:, 1] ** 2 - r * r
        disc = b * b - a * c
        ok = (disc >= 0) & (a > 1e-15)
        sq = np.sqrt(np.where(ok, disc, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            roots = [(-b - sq) / a, (-b + sq) / a]
        best = np.full(d.shape[0], np.inf)
        for t in roots:
            z = o[:, 2] + t * d[:, 2]
            good = ok & (t > T_MIN) & (np.abs(z) <= hz)
            best = np.where(good & (t < best), t, best)
        with np.errstate(divide="ignore", invalid="ignore"):
            for zc in (-hz, hz):
                t = (zc - o[:, 2]) / d[:, 2]
                x = o[:, 0] + t * d[:, 0]
                y = o[:, 1] + t * d[:, 1]
                good = (t > T_MIN) & (x * x + y * y <= r * r)
                best = np.where(good & (t < best), t, best)
        return best

    def normal_local(self, p):
        r, hz = self.size[0], self.size[2]
        side = np.abs(np.abs(p[:, 2]) - hz) > 1e-6 * max(hz, 1.0)
        radial = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2)
        # A point on the rim counts as a cap unless it is clearly on the side.
        side &= radial >= r * (1 - 1e-6)
        n = np.zeros_like(p)
        n[:, 2] = np.sign(p[:, 2])
        n[side, 0] = p[side, 0] / r
        n[side, 1] = p[side, 1] / r
        n[side, 2] = 0.0
        return n


class Ground(Primitive):
    """The plane z = center[2]; only hit from above (rays with d_z < 0)."""

    def _intersect_local(self, o, d):
        o = np.broadcast_to(o, d.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -o[:, 2] / d[:, 2]
        return np.where((d[:, 2] < 0) & (o[:, 2] > 0) & (t > T_MIN), t, np.inf)

    def normal_local(self, p):
        n = np.zeros_like(p)
        n[:, 2] = 1.0
        return n

    def bounding_radius(self) -> float:
        return np.inf


class Room(Primitive):
    """Walls and ceiling seen from inside; the normal points into the room."""

    def _intersect_local(self, o, d):
        # From inside, the exit is the nearest of the three walls the ray heads for.
        inv = 1.0 / np.where(d == 0, 1e-300, d)  # a zero component: that wall is never reached
        wall = np.where(d >= 0, self.size, -self.size)
        tfar = ((wall - o) * inv).min(axis=1)
        return np.where(tfar > T_MIN, tfar, np.inf)

    def normal_local(self, p):
        return -_box_normal(p, self.size)

    def bounding_radius(self) -> float:
        return np.inf


KINDS = {"ellipsoid": Ellipsoid, "box": Box, "cylinder": Cylinder}
