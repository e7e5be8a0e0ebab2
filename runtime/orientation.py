"""Views turned upright before the network, in quarter turns, and their maps turned back.

A network trained on upright photographs finds far less depth in views that
show the world sideways (cameras rolled by 90 degrees: portrait photos, the
Middlebury temple's ring). Each view is turned by k quarter turns
counter-clockwise so that the scene's up direction points up in the image, the
network runs on the turned views with their turned cameras, and the maps are
turned back onto the original grid: outputs keep the view's own camera.

Conventions: image x right, y down; a camera's rows ``R[0]``, ``R[1]``, ``R[2]``
are its image x, image y and viewing directions in world coordinates; a map of
an image at 1/``stride`` holds map pixel (i, j) at image pixel (stride*i, stride*j).

Exactness: a plain quarter turn maps image column x to row W-1-x, which moves
the map grid by stride-1 pixels. A turn here maps column x to row W-stride-x
(the image rolled by stride-1 rows, those rows filled by the edge, the last
stride-1 columns dropped), so the turned view's map pixels are the original
view's map pixels, and ``np.rot90(map, -k)`` is exact.

    scene_up(cameras) -> unit world vector or None
    quarter_turns(camera, up, parity=None) -> k in 0..3
    group_turns(cameras, up) -> one network call's turns, reference first
    turn_view(image, camera, k, stride) -> (image, camera)
    unturn_map(a, k) -> a in the original orientation
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from pvamvs.core.camera import Camera

# Rows of a camera's rotation after one counter-clockwise turn: new x = old y, new y = -old x.
_Q = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
_SIN_10_DEGREES = float(np.sin(np.radians(10)))  # views clearly tilted against up
# A view is turned only when up lies more than 60 degrees from its image up: the
# scene's up is an estimate (an arc's image axes lean with it), and a view 45-60
# degrees off gains little from a turn that could as well make it worse.
_KEEP_COS = float(np.cos(np.radians(60)))


def _family_axis(rows: np.ndarray) -> tuple[np.ndarray, float]:
    """The direction a family of unit vectors (or their negatives) agrees on, and
    how well: 1 when all are parallel or antiparallel, 1/3 for no agreement, 1/2
    for directions spread over a plane (the image x axes of a ring of upright views;
    the image y axes of a ring at elevation e agree to about cos(e)^2)."""
    vals, vecs = np.linalg.eigh(rows.T @ rows)
    return vecs[:, 2], float(vals[2] / len(rows))


def scene_up(cameras: Sequence[Camera]) -> np.ndarray | None:
    """The world direction the cameras show as up, or None when they do not tell.

    Candidates: the axis the cameras' image y axes agree on (upright or upside-down
    views) and the axis their image x axes agree on (views rolled by 90 degrees).
    When both agree (an arc, a straight walk), the one along which the camera
    centres spread less is up (cameras circle or walk beside what they photograph),
    the image y axis unless that spread is at most half the other's. Sign: as most
    images show it when their y axes agree on it, else the side the cameras look
    away from (they look down on what they photograph).

    When neither family agrees (a ring looking down by more than about 40 degrees,
    views rolled every way), the normal of the plane the camera centres lie in is
    up if they spread over it, on the side the cameras look away from."""
    if len(cameras) < 2:
        return None
    R = np.stack([np.asarray(c.R, np.float64) for c in cameras])
    centres = np.stack([np.asarray(c.center, np.float64) for c in cameras])
    centres = centres - centres.mean(0)
    found = [_family_axis(R[:, row]) for row in (1, 0)]  # image y axes, image x axes
    agreed = [(axis, row) for (axis, strength), row in zip(found, (1, 0)) if strength >= 0.6]
    if not agreed:
        return _ring_up(R, _plane_normal(centres))
    axis, row = agreed[0]
    if len(agreed) == 2:
        spread_y, spread_x = (float(np.mean((centres @ a) ** 2)) for a, _ in agreed)
        if spread_x <= 0.5 * spread_y:
            axis, row = agreed[1]
    if row == 1:
        shown = float(np.mean(-R[:, 1] @ axis))
        if abs(shown) >= 0.5:
            return axis if shown > 0 else -axis
    looking = float(np.mean(R[:, 2] @ axis))
    if abs(looking) < 0.02:
        return None
    return axis if looking < 0 else -axis


def _plane_normal(centres: np.ndarray) -> np.ndarray | None:
    """The normal of the plane the camera centres (about their mean) spread over,
    or None when they lie along a line, fill a volume or are fewer than three."""
    if len(centres) < 3:
        return None
    spread, axes = np.linalg.eigh(centres.T @ centres / len(centres))
    if spread[2] <= 0 or spread[1] < 0.1 * spread[2] or spread[0] > 0.05 * spread[1]:
        return None
    return axes[:, 0]


def _ring_up(R: np.ndarray, normal: np.ndarray | None) -> np.ndarray | None:
    """Up as the centres' plane normal, on the side the cameras look away from,
    when they look down or up across it by at least 10 degrees."""
    if normal is None:
        return None
    looking = float(np.mean(R[:, 2] @ normal))
    if abs(looking) < _SIN_10_DEGREES:
        return None
    return normal if looking < 0 else -normal


def quarter_turns(camera: Camera, up: np.ndarray | None, parity: int | None = None) -> int:
    """k counter-clockwise quarter turns that bring ``up`` nearest to image up
    (0 when ``up`` is None, along the viewing direction or within 60 degrees of
    image up); ``parity`` 0 or 1 restricts k to even or odd values (views of one
    network call share one shape)."""
    if up is None:
        return 0
    v = np.asarray(camera.R, np.float64) @ np.asarray(up, np.float64)  # up in camera coordinates
    if np.hypot(v[0], v[1]) < 0.2:
        return 0
    # up appears in the image at angle a (x right, y down); a CCW turn adds 90 degrees to every
    # direction's angle measured towards -y, i.e. rotates (x, y) to (y, -x).
    if parity is None and -v[1] >= np.hypot(v[0], v[1]) * _KEEP_COS:
        return 0  # near enough upright: a turn would trade one tilt for another
    best, cost = 0, -np.inf
    x, y = float(v[0]), float(v[1])
    for k in range(4):
        if parity is not None and k % 2 != parity:
            x, y = y, -x
            continue
        if -y > cost:
            best, cost = k, -y
        x, y = y, -x
    return best


def group_turns(cameras: Sequence[Camera], up: np.ndarray | None) -> list[int]:
    """The quarter turns of one network call's views (the reference first): each
    view's own, or, for a view of the other parity, its nearest of the reference's
    (the views of one call share one shape)."""
    ref = quarter_turns(cameras[0], up)
    return [ref] + [quarter_turns(c, up, ref % 2) for c in cameras[1:]]


def turn_view(image: np.ndarray, camera: Camera, k: int, stride: int) -> tuple[np.ndarray, Camera]:
    """``image`` [H, W, ...] and its camera turned by ``k`` counter-clockwise
    quarter turns so that maps at 1/``stride`` stay on the original grid (see
    the module docstring)."""
    s = stride - 1
    for _ in range(k % 4):
        h, w = image.shape[:2]
        rot = np.rot90(image, 1)  # rot[y, x] = image[x, w - 1 - y]
        image = np.concatenate([rot[s:], np.repeat(rot[-1:], s, axis=0)]) if s else rot
        A = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, w - 1.0 - s], [0.0, 0.0, 1.0]])
        ext = camera.extrinsic.copy()
        ext[:3] = _Q @ ext[:3]
        camera = dataclasses.replace(camera, K=A @ camera.K @ _Q.T, extrinsic=ext, size=(h, w))
    return np.ascontiguousarray(image), camera


def unturn_map(a: np.ndarray, k: int) -> np.ndarray:
    """A map of a view turned by ``k`` (:func:`turn_view`) in the view's own orientation."""
    return np.ascontiguousarray(np.rot90(a, -(k % 4)))
