"""Pinhole cameras and the projection algebra the network is fed with."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Camera:
    """``K`` [3,3] intrinsics in image pixels; ``extrinsic`` [4,4] world->camera.

    ``depth_min``/``depth_interval``/``depth_num``/``depth_max`` come from an
    MVSNet cam file's last line when it has one (None otherwise).
    """

    K: np.ndarray
    extrinsic: np.ndarray
    depth_min: float | None = None
    depth_interval: float | None = None
    depth_num: int | None = None
    depth_max: float | None = None

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.extrinsic = np.asarray(self.extrinsic, dtype=np.float64).reshape(4, 4)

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
        return Camera(K, self.extrinsic.copy(), self.depth_min, self.depth_interval, self.depth_num, self.depth_max)

    def cropped(self, x0: float, y0: float) -> "Camera":
        """The camera of an image whose top-left (x0, y0) pixels were cut off."""
        K = self.K.copy()
        K[0, 2] -= x0
        K[1, 2] -= y0
        return Camera(K, self.extrinsic.copy(), self.depth_min, self.depth_interval, self.depth_num, self.depth_max)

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
