"""MVSNet's view-selection weight of one point seen by two views (Yao et al., 2018).

G(theta) for the angle theta between the two viewing rays at the point: a
piecewise Gaussian centred on THETA0 = 5 degrees, sigma 1 below and 10 above.
A pair's score is the sum of G over the points both views see.
"""
from __future__ import annotations

import numpy as np

THETA0, SIGMA_LOW, SIGMA_HIGH = 5.0, 1.0, 10.0


def mvsnet_angle_score(theta_deg: np.ndarray) -> np.ndarray:
    sigma = np.where(theta_deg <= THETA0, SIGMA_LOW, SIGMA_HIGH)
    return np.exp(-((theta_deg - THETA0) ** 2) / (2 * sigma**2))
