"""Preview panels a person can look at: reference image | depth | confidence."""
from __future__ import annotations

import os

import cv2
import numpy as np

from pvamvs.core.atomic import write_bytes_atomic


def colorize(values: np.ndarray, lo: float, hi: float, invalid: np.ndarray | None = None) -> np.ndarray:
    """uint8 BGR with OpenCV's TURBO map; ``invalid`` pixels black."""
    v = np.nan_to_num((values - lo) / max(hi - lo, 1e-12), nan=0.0).clip(0, 1)
    out = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    if invalid is not None:
        out[invalid] = 0
    return out


def preview_panel(image: np.ndarray, depth: np.ndarray, confidence: np.ndarray, depth_range: tuple[float, float], height: int = 160) -> np.ndarray:
    h = height
    def fit(a: np.ndarray, interp) -> np.ndarray:
        w = max(1, int(round(a.shape[1] * h / a.shape[0])))
        return cv2.resize(a, (w, h), interpolation=interp)

    rgb = (np.clip(image, 0, 1) * 255).astype(np.uint8)[..., ::-1]
    d = colorize(depth, *depth_range, invalid=~np.isfinite(depth))
    c = colorize(confidence, 0.0, 1.0)
    gap = np.full((h, 4, 3), 255, np.uint8)
    return np.hstack([fit(rgb, cv2.INTER_AREA), gap, fit(d, cv2.INTER_NEAREST), gap, fit(c, cv2.INTER_NEAREST)])


def write_preview(path: str | os.PathLike, panel: np.ndarray) -> None:
    ok, data = cv2.imencode(".png", panel)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    write_bytes_atomic(path, data.tobytes())
