"""LVDT kinematics: the three linear-motor displacements and the tilt vector, both ways.

Each finger bellow runs from the joint's plane (radius ``d`` at angle ``beta_i``) to the tip
plate, ``h`` above the joint, so its rest length is ``h``.  The closed hydraulic circuit has
constant volume: the control bellow (and the LVDT on its linear motor) moves ``area_ratio``
times the finger bellow.

Forward, exact: ``z_i = |R (a_i + h e3) - a_i| - h`` with ``a_i = d (cos b_i, sin b_i, 0)``.
Forward, linear: ``z_i = d (B^T p)_i`` (plus a common mode that cancels below).
Inverse, closed form: ``p = 2/(3d) B z``; the exact inverse refines it by a chord iteration.
"""

from __future__ import annotations

import math
from typing import Final

from hal.model.geometry import BELLOWS_ANGLES_RAD, TORQUE_DIRECTIONS

_B: Final = TORQUE_DIRECTIONS  # columns of Eq. 13's B: B[i] = (B_1i, B_2i)
_ANCHORS: Final = tuple((math.cos(b), math.sin(b)) for b in BELLOWS_ANGLES_RAD)
_S32: Final = math.sqrt(3.0) / 2.0
assert _B == ((1.0, 0.0), (-0.5, _S32), (-0.5, -_S32))


def bellows_from_tilt_exact(
    lever_arm_m: float, joint_offset_m: float, p1: float, p2: float
) -> tuple[float, float, float]:
    """Exact finger-bellow displacements ``z_i`` [m] for the tilt vector ``p``.

    With ``x_i = tau_i . p`` (the unit torque direction of bellow ``i``) the bellow's
    length is ``L_i^2 = h^2 + 2 h d x_i + 2 d^2 x_i^2 / (1 + cos alpha)``: the top anchor
    ``R (a_i + h e3)`` minus the base anchor ``a_i``, using ``R a_i . u = 0`` and Eq. 2 in
    the form ``R = I + [p]x + [p]x^2 / (1 + cos alpha)``.  ``z_i = L_i - h`` is evaluated
    as ``(L_i^2 - h^2) / (L_i + h)`` to keep its precision near the rest pose.
    """
    d, h = lever_arm_m, joint_offset_m
    c = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    k = 2.0 * d * d / (1.0 + c)
    hd2 = 2.0 * h * d
    x1 = _B[0][0] * p1 + _B[0][1] * p2
    x2 = _B[1][0] * p1 + _B[1][1] * p2
    x3 = _B[2][0] * p1 + _B[2][1] * p2
    q1 = hd2 * x1 + k * x1 * x1
    q2 = hd2 * x2 + k * x2 * x2
    q3 = hd2 * x3 + k * x3 * x3
    hh = h * h
    return (
        q1 / (math.sqrt(hh + q1) + h),
        q2 / (math.sqrt(hh + q2) + h),
        q3 / (math.sqrt(hh + q3) + h),
    )


class ExactForward:
    """The sum ``z_1 + z_2 + z_3`` of ``bellows_from_tilt_exact`` for one finger's
    geometry, with its constants precomputed: the supervisor's common-mode check calls it
    once per tick and finger (docs/safety.md)."""

    __slots__ = ("_dd2", "_h", "_hd2", "_hh")

    def __init__(self, lever_arm_m: float, joint_offset_m: float) -> None:
        d, h = lever_arm_m, joint_offset_m
        self._dd2 = 2.0 * d * d
        self._hd2 = 2.0 * h * d
        self._hh = h * h
        self._h = h

    def bellows_sum(self, p1: float, p2: float) -> float:
        """``sum(bellows_from_tilt_exact(d, h, p1, p2))`` [m]; NaN for a NaN tilt."""
        c2 = 1.0 - p1 * p1 - p2 * p2
        c = math.sqrt(c2) if c2 > 0.0 else 0.0
        k = self._dd2 / (1.0 + c)
        hd2, hh, h = self._hd2, self._hh, self._h
        x2 = -0.5 * p1 + _S32 * p2  # tau_i . p, tau_i the columns of _B
        x3 = -0.5 * p1 - _S32 * p2
        q1 = p1 * (hd2 + k * p1)
        q2 = x2 * (hd2 + k * x2)
        q3 = x3 * (hd2 + k * x3)
        return (
            q1 / (math.sqrt(hh + q1) + h)
            + q2 / (math.sqrt(hh + q2) + h)
            + q3 / (math.sqrt(hh + q3) + h)
        )


def bellows_from_tilt_geometric(
    lever_arm_m: float, joint_offset_m: float, p1: float, p2: float
) -> tuple[float, float, float]:
    """The same displacements computed from the anchor points, as a slow reference."""
    d, h = lever_arm_m, joint_offset_m
    c = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
    k = 1.0 / (1.0 + c)
    # R = I + [p]x + k [p]x^2, [p]x = [[0,0,p2],[0,0,-p1],[-p2,p1,0]]
    r = (
        (1.0 - k * p2 * p2, k * p1 * p2, p2),
        (k * p1 * p2, 1.0 - k * p1 * p1, -p1),
        (-p2, p1, c),
    )
    out = []
    for ca, sa in _ANCHORS:
        a = (d * ca, d * sa, h)
        top = [sum(r[row][col] * a[col] for col in range(3)) for row in range(3)]
        top[0] -= d * ca
        top[1] -= d * sa
        out.append(math.sqrt(sum(v * v for v in top)) - h)
    return (out[0], out[1], out[2])


def bellows_from_tilt_linear(
    lever_arm_m: float, p1: float, p2: float
) -> tuple[float, float, float]:
    """First-order bellow displacements ``z = d B^T p`` [m]."""
    d = lever_arm_m
    return (
        d * (_B[0][0] * p1 + _B[0][1] * p2),
        d * (_B[1][0] * p1 + _B[1][1] * p2),
        d * (_B[2][0] * p1 + _B[2][1] * p2),
    )


def tilt_from_bellows(lever_arm_m: float, z1: float, z2: float, z3: float) -> tuple[float, float]:
    """Closed-form inverse ``p = 2/(3d) B z``; a common-mode displacement cancels."""
    g = 2.0 / (3.0 * lever_arm_m)
    return (
        g * (_B[0][0] * z1 + _B[1][0] * z2 + _B[2][0] * z3),
        g * (_B[0][1] * z1 + _B[1][1] * z2 + _B[2][1] * z3),
    )


def tilt_from_bellows_exact(
    lever_arm_m: float,
    joint_offset_m: float,
    z1: float,
    z2: float,
    z3: float,
    iterations: int = 3,
) -> tuple[float, float]:
    """Inverse of the exact forward map.

    Given ``cos alpha``, each bellow's length equation is a quadratic in its own
    ``x_i = tau_i . p``: ``K x^2 + 2 h d x - (z^2 + 2 h z) = 0`` with
    ``K = 2 d^2 / (1 + cos alpha)``, solved in the cancellation-free form
    ``x = 2 q / (2 h d + sqrt(4 h^2 d^2 + 4 K q))``.  Then ``p = 2/3 sum tau_i x_i``.
    ``cos alpha`` comes from the previous estimate, starting from the closed form; it
    enters only through ``K``.  Worst tip error over phi (d = 15 mm, h = 50 mm), for 0 (the
    closed form), 1, 2 and 3 passes: at 10 deg 1.1e-3, 2.4e-7, 5e-11, 1e-14 deg; at 30 deg
    0.11, 8.9e-4, 7.1e-6, 5.6e-8 deg.
    """
    d, h = lever_arm_m, joint_offset_m
    (b11, b12), (b21, b22), (b31, b32) = _B
    g = 2.0 / (3.0 * d)
    p1 = g * (b11 * z1 + b21 * z2 + b31 * z3)
    p2 = g * (b12 * z1 + b22 * z2 + b32 * z3)
    hd2 = 2.0 * h * d
    hd2sq = hd2 * hd2
    q1 = z1 * z1 + 2.0 * h * z1
    q2 = z2 * z2 + 2.0 * h * z2
    q3 = z3 * z3 + 2.0 * h * z3
    for _ in range(iterations):
        c = math.sqrt(max(0.0, 1.0 - p1 * p1 - p2 * p2))
        k4 = 8.0 * d * d / (1.0 + c)
        x1 = 2.0 * q1 / (hd2 + math.sqrt(max(0.0, hd2sq + k4 * q1)))
        x2 = 2.0 * q2 / (hd2 + math.sqrt(max(0.0, hd2sq + k4 * q2)))
        x3 = 2.0 * q3 / (hd2 + math.sqrt(max(0.0, hd2sq + k4 * q3)))
        p1 = (2.0 / 3.0) * (b11 * x1 + b21 * x2 + b31 * x3)
        p2 = (2.0 / 3.0) * (b12 * x1 + b22 * x2 + b32 * x3)
    return (p1, p2)


class ExactInverse:
    """``tilt_from_bellows_exact`` for one finger's geometry, with its constants precomputed.

    The controller calls this once per tick and finger, so the passes are unrolled for the
    usual one or two and nothing is looked up but locals.
    """

    __slots__ = ("_eight_d2", "_g", "_h2", "_hd2", "_hd2sq", "passes")

    def __init__(self, lever_arm_m: float, joint_offset_m: float, passes: int = 1) -> None:
        if passes < 1:
            raise ValueError(f"passes must be >= 1, got {passes}")
        d, h = lever_arm_m, joint_offset_m
        self._g = 2.0 / (3.0 * d)
        self._h2 = 2.0 * h
        self._hd2 = 2.0 * h * d
        self._hd2sq = self._hd2 * self._hd2
        self._eight_d2 = 8.0 * d * d
        self.passes = passes

    def tilt(self, z1: float, z2: float, z3: float) -> tuple[float, float]:
        """Tilt vector ``p`` from the three finger-bellow displacements [m]."""
        g = self._g
        # closed form p = 2/(3d) B z, B's columns (1, 0), (-1/2, s), (-1/2, -s)
        p1 = g * (z1 - 0.5 * (z2 + z3))
        p2 = g * _S32 * (z2 - z3)
        h2 = self._h2
        hd2 = self._hd2
        hd2sq = self._hd2sq
        eight_d2 = self._eight_d2
        q1 = z1 * (z1 + h2)
        q2 = z2 * (z2 + h2)
        q3 = z3 * (z3 + h2)
        for _ in range(self.passes):
            c2 = 1.0 - p1 * p1 - p2 * p2
            c = math.sqrt(c2) if c2 > 0.0 else 0.0
            k4 = eight_d2 / (1.0 + c)
            # A bellow shorter than physically possible (garbage readings) would take the
            # root of a negative number: clamp, so that the inverse is total and never raises.
            r1 = hd2sq + k4 * q1
            r2 = hd2sq + k4 * q2
            r3 = hd2sq + k4 * q3
            x1 = 2.0 * q1 / (hd2 + (math.sqrt(r1) if r1 > 0.0 else 0.0))
            x2 = 2.0 * q2 / (hd2 + (math.sqrt(r2) if r2 > 0.0 else 0.0))
            x3 = 2.0 * q3 / (hd2 + (math.sqrt(r3) if r3 > 0.0 else 0.0))
            p1 = (2.0 / 3.0) * (x1 - 0.5 * (x2 + x3))
            p2 = (2.0 / 3.0) * _S32 * (x2 - x3)
        return (p1, p2)
