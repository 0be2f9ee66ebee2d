"""The tilt plane of the protocol: ``x = alpha cos(phi)``, ``y = alpha sin(phi)``, degrees."""

from __future__ import annotations

import math
from typing import Any


def xy_deg(alpha_deg: float, phi_deg: float) -> tuple[float, float]:
    """A pose (alpha, phi) in degrees as its point in the tilt plane, in degrees."""
    phi = math.radians(phi_deg)
    return alpha_deg * math.cos(phi), alpha_deg * math.sin(phi)


def distance_deg(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance of two tilt-plane points, in degrees."""
    return math.hypot(a[0] - b[0], a[1] - b[1])


def pose_xy(finger: Any, prefix: str = "") -> tuple[float, float] | None:
    """``(x, y)`` of a status finger's ``{prefix}alpha_deg``/``{prefix}phi_deg`` (None: unknown).

    ``prefix`` is ``""`` (measured), ``"ref_"`` or ``"target_"``.
    """
    if not isinstance(finger, dict):
        return None
    alpha: Any = finger.get(f"{prefix}alpha_deg")
    phi: Any = finger.get(f"{prefix}phi_deg")
    if not (_is_number(alpha) and _is_number(phi)):
        return None
    return xy_deg(float(alpha), float(phi))


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)
