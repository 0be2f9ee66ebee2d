"""Poses of tilt vectors on arrays: ``gripperd.display``'s ``polar_deg`` and ``plane_deg``
for (..., 2) arrays of tilt vectors, for the batch outputs, recordings and plots."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gripperd.display import PHI_MIN_ALPHA_DEG

Array = NDArray[np.float64]


def polar_deg(p: Array) -> tuple[Array, Array]:
    """``(alpha, phi)`` [deg] of tilt vectors (..., 2): ``gripperd.display.polar_deg`` on arrays.

    phi is in (-180, 180], and NaN below ``PHI_MIN_ALPHA_DEG`` (where it is mostly noise)
    and wherever alpha is NaN; alpha is at most 90.
    """
    p1, p2 = p[..., 0], p[..., 1]
    with np.errstate(invalid="ignore"):
        alpha: Array = np.degrees(np.arcsin(np.minimum(np.hypot(p1, p2), 1.0)))
        phi: Array = np.degrees(np.arctan2(p2, p1))
        phi = np.where(phi <= -180.0, phi + 360.0, phi)
        phi = np.where(alpha >= PHI_MIN_ALPHA_DEG, phi, np.nan)
    return alpha, phi


def plane_deg(p: Array) -> tuple[Array, Array]:
    """``(x, y) = alpha (cos phi, sin phi)`` [deg] of tilt vectors (..., 2), continuous at 0.

    ``gripperd.display.plane_deg`` on arrays: (0, 0) at the straight finger, NaN where
    the tilt vector is unknown.
    """
    p1, p2 = p[..., 0], p[..., 1]
    r = np.hypot(p1, p2)
    with np.errstate(invalid="ignore", divide="ignore"):
        alpha = np.degrees(np.arcsin(np.minimum(r, 1.0)))
        scale = np.where(r == 0.0, 0.0, alpha / np.where(r == 0.0, 1.0, r))
    x: Array = p1 * scale
    y: Array = p2 * scale
    return x, y
