"""Rigid-body dynamics of one finger in tilt-vector coordinates (smooth through alpha = 0).

A thin stick on a cardan joint, with the bellows' restoring torque and the oil's damping;
``tilt_acceleration`` is the closed form of Lagrange's equations in ``p``, derived in
docs/design.md (*Frames and signs*, the dynamics) and checked against independent models
by tests/test_dynamics.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hal.model.kinematics import tilt_angle
from hal.model.params import FingerParams


@dataclass(frozen=True, slots=True)
class DynamicsCoefficients:
    """The few numbers the equations of motion need, precomputed from ``FingerParams``."""

    inv_inertia: float  # 1 / I1 [1/(kg m^2)]
    stiffness: float  # k [N m / rad]
    damping: float  # b [N m s / rad]

    @classmethod
    def from_params(cls, params: FingerParams) -> DynamicsCoefficients:
        return cls(
            inv_inertia=1.0 / params.inertia_kgm2,
            stiffness=params.bending_stiffness_nm_per_rad,
            damping=params.damping_nms_per_rad,
        )


def alpha_over_sin(s: float) -> float:
    """``asin(s) / s``, smooth at ``s = 0`` (series below 1e-4)."""
    if s < 1e-4:
        return 1.0 + s * s / 6.0
    return math.asin(min(1.0, s)) / s


def tilt_acceleration(
    coef: DynamicsCoefficients,
    p1: float,
    p2: float,
    v1: float,
    v2: float,
    tx: float,
    ty: float,
) -> tuple[float, float]:
    """``pddot`` [1/s^2] for tilt ``p``, its rate ``v = pdot`` [1/s], body torque ``tau*`` [N m]."""
    r2 = p1 * p1 + p2 * p2
    c2 = 1.0 - r2
    c = math.sqrt(c2)
    pt = (p1 * tx + p2 * ty) / (1.0 + c)
    elastic = coef.stiffness * alpha_over_sin(math.sqrt(r2)) * c
    pv = p1 * v1 + p2 * v2
    centripetal = v1 * v1 + v2 * v2 + pv * pv / c2
    inv_i = coef.inv_inertia
    a1 = inv_i * (tx - p1 * pt - elastic * p1 - coef.damping * v1) - p1 * centripetal
    a2 = inv_i * (ty - p2 * pt - elastic * p2 - coef.damping * v2) - p2 * centripetal
    return (a1, a2)


def mechanical_energy(params: FingerParams, p1: float, p2: float, v1: float, v2: float) -> float:
    """Kinetic plus elastic energy [J]; conserved without damping or actuation."""
    c2 = 1.0 - p1 * p1 - p2 * p2
    pv = p1 * v1 + p2 * v2
    kinetic = 0.5 * params.inertia_kgm2 * (v1 * v1 + v2 * v2 + pv * pv / c2)
    alpha = tilt_angle(p1, p2)
    return kinetic + 0.5 * params.bending_stiffness_nm_per_rad * alpha * alpha
