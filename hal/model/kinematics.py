"""Finger kinematics: Eq. 2 rotation, the Jacobians, tilt-vector and polar coordinates.

Conventions (docs/design.md, checked in tests/test_kinematics.py):

* The tip orientation is a rotation by ``alpha`` about ``n = (cos phi, sin phi, 0)``;
  Eq. 2 equals ``Rz(phi) Rx(alpha) Rz(-phi)``.
* The tilt vector is ``p = sin(alpha) (cos phi, sin phi)``.  It is smooth through the
  straight finger (alpha = 0), where the polar pair (alpha, phi) is singular.
* Eq. 6 gives the angular velocity in the inertial frame; Euler's equation (Eq. 1) needs the
  body-frame Jacobian, whose third row is ``-(1 - cos alpha)``.  Their upper 2x2 blocks
  ``J*`` agree, and ``det J* = sin alpha``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

Matrix = NDArray[np.float64]


def rotation(alpha: float, phi: float) -> Matrix:
    """Eq. 2: the tip frame's orientation in the inertial frame."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cf, sf = math.cos(phi), math.sin(phi)
    v = 1.0 - ca
    return np.array(
        [
            [1.0 - v * sf * sf, v * sf * cf, sa * sf],
            [v * sf * cf, 1.0 - v * cf * cf, -sa * cf],
            [-sa * sf, sa * cf, ca],
        ]
    )


def rotation_from_tilt(p1: float, p2: float) -> Matrix:
    """Eq. 2 written in the tilt vector: ``R = I + [p]x + [p]x^2 / (1 + cos alpha)``."""
    c = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    px = np.array([[0.0, 0.0, p2], [0.0, 0.0, -p1], [-p2, p1, 0.0]])
    out: Matrix = np.eye(3) + px + (px @ px) / (1.0 + c)
    return out


def tip_direction(alpha: float, phi: float) -> tuple[float, float, float]:
    """``u = R e3 = (sin a sin f, -sin a cos f, cos a)``: the unit vector along the finger."""
    sa = math.sin(alpha)
    return (sa * math.sin(phi), -sa * math.cos(phi), math.cos(alpha))


def tip_direction_from_tilt(p1: float, p2: float) -> tuple[float, float, float]:
    """The finger's unit vector from the tilt vector: ``(p2, -p1, cos alpha)``."""
    return (p2, -p1, math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2)))


def jacobian_inertial(alpha: float, phi: float) -> Matrix:
    """Eq. 6 as printed: ``omega_inertial = J qdot`` with ``q = (alpha, phi)``."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cf, sf = math.cos(phi), math.sin(phi)
    return np.array([[cf, -sa * sf], [sf, sa * cf], [0.0, 1.0 - ca]])


def jacobian_body(alpha: float, phi: float) -> Matrix:
    """Body-frame Jacobian ``omega_body = J_b qdot``: Eq. 6 with third row ``-(1 - cos a)``."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cf, sf = math.cos(phi), math.sin(phi)
    return np.array([[cf, -sa * sf], [sf, sa * cf], [0.0, -(1.0 - ca)]])


def jacobian_star(alpha: float, phi: float) -> tuple[float, float, float, float]:
    """Upper 2x2 block ``J*`` (row-major ``j11, j12, j21, j22``) shared by both Jacobians."""
    sa = math.sin(alpha)
    cf, sf = math.cos(phi), math.sin(phi)
    return (cf, -sa * sf, sf, sa * cf)


def tilt_from_polar(alpha: float, phi: float) -> tuple[float, float]:
    """``p = sin(alpha) (cos phi, sin phi)``."""
    sa = math.sin(alpha)
    return (sa * math.cos(phi), sa * math.sin(phi))


def polar_from_tilt(p1: float, p2: float) -> tuple[float, float]:
    """``(tilt_angle(p), phi = atan2(p2, p1))``, phi in (-pi, pi] (0 at the centre)."""
    return (tilt_angle(p1, p2), math.atan2(p2, p1))


def tilt_rate_from_polar(
    alpha: float, phi: float, alpha_dot: float, phi_dot: float
) -> tuple[float, float]:
    """``pdot`` from ``(alpha, phi)`` and their rates."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cf, sf = math.cos(phi), math.sin(phi)
    return (
        ca * cf * alpha_dot - sa * sf * phi_dot,
        ca * sf * alpha_dot + sa * cf * phi_dot,
    )


def tilt_angle(p1: float, p2: float) -> float:
    """Tilt angle ``alpha = asin |p|`` [rad], in [0, pi/2].

    An unknown tilt (NaN) gives NaN, not pi/2 (``min(1.0, nan)`` would be 1.0).
    """
    r = math.hypot(p1, p2)
    return math.asin(1.0 if r > 1.0 else r)


def torque_plane_map(p1: float, p2: float, s1: float, s2: float) -> tuple[float, float]:
    """``G(p) s`` with ``G = I + p p^T / (cos a (1 + cos a))``, the identity at the centre.

    ``G`` maps a sliding vector in tilt coordinates to the body torque plane: the generalised
    force in ``p`` of a body torque ``tau*`` is ``G tau*`` (``G`` is symmetric), so
    ``sigma^T G tau* = (G sigma)^T tau*`` and the simplex regions apply to ``G sigma``.
    """
    c = math.sqrt(max(1e-12, 1.0 - p1 * p1 - p2 * p2))
    k = (p1 * s1 + p2 * s2) / (c * (1.0 + c))
    return (s1 + k * p1, s2 + k * p2)


def angle_between_tips(p1: float, p2: float, q1: float, q2: float) -> float:
    """Angle [rad] between the finger directions of tilt vectors ``p`` and ``q``.

    This is the tip-direction error of the metrics and of ``status``: it is the same in
    every coordinate system, well defined at the centre, and NaN for an unknown tilt.
    """
    ux, uy, uz = tip_direction_from_tilt(p1, p2)
    vx, vy, vz = tip_direction_from_tilt(q1, q2)
    # atan2 of |u x v| and u . v: accurate for small angles too.
    cx, cy, cz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    dot = ux * vx + uy * vy + uz * vz
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), dot)
