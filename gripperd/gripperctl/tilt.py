"""The tilt plane of the protocol: ``x = alpha cos(phi)``, ``y = alpha sin(phi)``, degrees.

A reply gives each pose (``gripperd.protocol.replies.Pose``) as alpha/phi and as x/y;
phi is ``null`` where it is not defined (alpha below
``gripperd.display.PHI_MIN_ALPHA_DEG``), so positions are taken from x/y where the reply
has them, from alpha/phi otherwise.
"""

from __future__ import annotations

import math
from typing import TypeGuard

from gripperd.display import PHI_MIN_ALPHA_DEG, polar_of_xy
from gripperd.protocol.replies import Pose

Point = tuple[float, float]


def xy_deg(alpha_deg: float, phi_deg: float) -> Point:
    """A pose (alpha, phi) in degrees as its point in the tilt plane, in degrees."""
    phi = math.radians(phi_deg)
    return alpha_deg * math.cos(phi), alpha_deg * math.sin(phi)


def distance_deg(a: Point, b: Point) -> float:
    """Distance of two tilt-plane points, in degrees."""
    return math.hypot(a[0] - b[0], a[1] - b[1])


def pose_xy(pose: Pose | None) -> Point | None:
    """``(x, y)`` of a pose (None: unknown).

    From its x/y when the reply has them, else from alpha and phi (a phi given below the
    threshold too: it is the point it has), else (0, 0) for alpha 0.
    """
    if pose is None:
        return None
    x, y = pose.x_deg, pose.y_deg
    if x is not None and y is not None:
        return x, y
    alpha, phi = pose.alpha_deg, pose.phi_deg
    if alpha is None:
        return None
    if phi is not None:
        return xy_deg(alpha, phi)
    return (0.0, 0.0) if alpha == 0.0 else None


def polar_pose(pose: Pose | None) -> Point | None:
    """``(alpha, phi)`` [deg] of a pose: an absolute jog to it (None: unknown).

    alpha and phi as the reply gives them; where phi is null (near the centre), from the
    pose's x/y, which are defined there.
    """
    if pose is None:
        return None
    if pose.alpha_deg is not None and pose.phi_deg is not None:
        return pose.alpha_deg, pose.phi_deg
    point = pose_xy(pose)
    return None if point is None else polar_of_xy(*point)


def distance_at_most_deg(pose: Pose, to: Point) -> float | None:
    """The distance of ``pose`` to ``to``, or an upper bound of it (None: unknown).

    Exact where the pose's point is known; for a pose near the centre whose direction the
    reply does not give (phi null, no x/y), ``alpha + |to|`` (the triangle inequality),
    so that a check against a tolerance never passes by guessing.
    """
    point = pose_xy(pose)
    if point is not None:
        return distance_deg(point, to)
    alpha = pose.alpha_deg
    if alpha is not None and alpha < PHI_MIN_ALPHA_DEG:
        return alpha + math.hypot(*to)
    return None


def is_number(value: object) -> TypeGuard[float]:
    """A finite JSON number (not a bool, not null)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
