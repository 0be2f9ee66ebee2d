"""The tilt plane of the protocol: ``x = alpha cos(phi)``, ``y = alpha sin(phi)``, degrees.

A status reply gives each pose as alpha/phi and (measured, target) as x/y; phi is
``null`` where it is not defined (alpha below ``gripperd.display.PHI_MIN_ALPHA_DEG``),
so positions are taken from x/y where the reply has them, from alpha/phi otherwise.
"""

from __future__ import annotations

import math
from typing import Any, TypeGuard

from gripperd.display import PHI_MIN_ALPHA_DEG

Point = tuple[float, float]


def xy_deg(alpha_deg: float, phi_deg: float) -> Point:
    """A pose (alpha, phi) in degrees as its point in the tilt plane, in degrees."""
    phi = math.radians(phi_deg)
    return alpha_deg * math.cos(phi), alpha_deg * math.sin(phi)


def polar_of_xy(x_deg: float, y_deg: float) -> Point:
    """``(alpha, phi)`` [deg] of a tilt-plane point: an absolute jog to it (phi 0 at 0)."""
    alpha = math.hypot(x_deg, y_deg)
    return alpha, math.degrees(math.atan2(y_deg, x_deg)) if alpha > 0.0 else 0.0


def distance_deg(a: Point, b: Point) -> float:
    """Distance of two tilt-plane points, in degrees."""
    return math.hypot(a[0] - b[0], a[1] - b[1])


def pose_xy(finger: Any, prefix: str = "") -> Point | None:
    """``(x, y)`` of a status finger's pose ``prefix`` (None: unknown).

    ``prefix`` is ``""`` (measured), ``"ref_"`` or ``"target_"``.  From ``{prefix}x_deg``
    and ``{prefix}y_deg`` when the reply has them, else from alpha and phi (also a phi
    an older gripperd sends below the threshold: it is the point it has), else (0, 0) for
    alpha 0.
    """
    if not isinstance(finger, dict):
        return None
    x: Any = finger.get(f"{prefix}x_deg")
    y: Any = finger.get(f"{prefix}y_deg")
    if is_number(x) and is_number(y):
        return float(x), float(y)
    alpha: Any = finger.get(f"{prefix}alpha_deg")
    phi: Any = finger.get(f"{prefix}phi_deg")
    if not is_number(alpha):
        return None
    if is_number(phi):
        return xy_deg(float(alpha), float(phi))
    return (0.0, 0.0) if float(alpha) == 0.0 else None


def polar_pose(finger: Any, prefix: str = "") -> Point | None:
    """``(alpha, phi)`` [deg] of pose ``prefix``: an absolute jog to it (None: unknown).

    alpha and phi as the reply gives them; where phi is null (near the centre), from the
    pose's x/y, which are defined there.
    """
    if not isinstance(finger, dict):
        return None
    alpha: Any = finger.get(f"{prefix}alpha_deg")
    phi: Any = finger.get(f"{prefix}phi_deg")
    if is_number(alpha) and is_number(phi):
        return float(alpha), float(phi)
    point = pose_xy(finger, prefix)
    return None if point is None else polar_of_xy(*point)


def distance_at_most_deg(finger: Any, prefix: str, to: Point) -> float | None:
    """The distance of pose ``prefix`` to ``to``, or an upper bound of it (None: unknown).

    Exact where the pose's point is known; for a pose near the centre whose direction the
    reply does not give (phi null, no x/y), ``alpha + |to|`` (the triangle inequality),
    so that a check against a tolerance never passes by guessing.
    """
    point = pose_xy(finger, prefix)
    if point is not None:
        return distance_deg(point, to)
    alpha: Any = finger.get(f"{prefix}alpha_deg") if isinstance(finger, dict) else None
    if is_number(alpha) and float(alpha) < PHI_MIN_ALPHA_DEG:
        return float(alpha) + math.hypot(*to)
    return None


def is_number(value: object) -> TypeGuard[float]:
    """A finite JSON number (not a bool, not null)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
