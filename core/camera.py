"""Pinhole cameras and the projection algebra the network is fed with.

Conventions: ``K`` in pixels of the image the camera belongs to, pixel (0, 0)
the centre of the top-left pixel; ``extrinsic`` world -> camera, camera looking
down +z; ``size`` (width, height) of that image when known. Points are rows
[M, 3] in float64; pixels rows [M, 2] (x right, y down).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Camera:
    """``K`` [3,3] intrinsics in image pixels; ``extrinsic`` [4,4] world->camera.

    ``depth_min``/``depth_interval``/``depth_num``/``depth_max`` come from an
    MVSNet cam file's last line when it has one (None otherwise). ``size``:
    the (width, height) of the image ``K`` refers to, when known.
    """

    K: np.ndarray
    extrinsic: np.ndarray
    depth_min: float | None = None
    depth_interval: float | None = None
    depth_num: int | None = None
    depth_max: float | None = None
    size: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.extrinsic = np.asarray(self.extrinsic, dtype=np.float64).reshape(4, 4)
        if self.size is not None:
            self.size = (int(self.size[0]), int(self.size[1]))

    @property
    def R(self) -> np.ndarray:
        return self.extrinsic[:3, :3]

    @property
    def t(self) -> np.ndarray:
        return self.extrinsic[:3, 3]

    @property
    def center(self) -> np.ndarray:
        return -self.R.T @ self.t

    def scaled(self, sx: float, sy: float | None = None) -> "Camera":
        """The camera of an image resized by (sx, sy): K's first two rows scaled."""
        sy = sx if sy is None else sy
        K = self.K.copy()
        K[0] *= sx
        K[1] *= sy
        size = None if self.size is None else (int(round(self.size[0] * sx)), int(round(self.size[1] * sy)))
        return Camera(K, self.extrinsic.copy(), self.depth_min, self.depth_interval, self.depth_num, self.depth_max, size)

    def cropped(self, x0: float, y0: float, size: tuple[int, int] | None = None) -> "Camera":
        """The camera of an image whose top-left (x0, y0) pixels were cut off (``size``: the crop's)."""
        K = self.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return Camera(K, self.extrinsic.copy(), self.depth_min, self.depth_interval, self.depth_num, self.depth_max, size)

    def with_size(self, size: tuple[int, int]) -> "Camera":
        """The same camera, knowing the size of its image."""
        return Camera(self.K, self.extrinsic, self.depth_min, self.depth_interval, self.depth_num, self.depth_max, size)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World points [M, 3] -> pixels [M, 2] and camera depths z [M] (pixels are
        inf/nan where z == 0; check z > 0)."""
        pc = np.asarray(points, dtype=np.float64) @ self.R.T + self.t
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = (pc @ self.K.T)[:, :2] / z[:, None]
        return uv, z

    def unproject(self, pixels: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixels [M, 2] at camera depths [M] -> world points [M, 3]."""
        pixels = np.asarray(pixels, dtype=np.float64)
        d = np.asarray(depth, dtype=np.float64)
        pix = np.concatenate([pixels, np.ones((len(pixels), 1))], axis=1) * d[:, None]
        return (pix @ np.linalg.inv(self.K).T - self.t) @ self.R  # R^T (X_cam - t)

    def inside(self, pixels: np.ndarray) -> np.ndarray:
        """bool [M]: the pixels fall in the image (needs ``size``)."""
        if self.size is None:
            raise ValueError("the camera's image size is not known")
        w, h = self.size
        return (pixels[:, 0] >= 0) & (pixels[:, 0] < w) & (pixels[:, 1] >= 0) & (pixels[:, 1] < h)

    def projection(self) -> np.ndarray:
        """4x4 ``[[K @ [R|t]], [0 0 0 1]]``."""
        P = np.eye(4)
        P[:3, :4] = self.K @ self.extrinsic[:3, :4]
        return P


def relative_projection(ref: Camera, src: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Rotation [3,3] and translation [3] of ``P_src @ inv(P_ref)`` in float64.

    A reference pixel (x, y) at depth d lands in the source at the
    dehomogenised ``rot @ [x, y, 1] * d + trans``.
    """
    rel = src.projection() @ np.linalg.inv(ref.projection())
    return rel[:3, :3], rel[:3, 3]
