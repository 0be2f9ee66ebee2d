"""Actuator geometry of Eq. 13: three bellows on a circle of radius d around the finger axis.

A pushing force ``F`` along the finger axis, applied at angle ``beta`` on radius ``d``, gives
the body-frame torque ``d F (sin beta, -cos beta)``.  Eq. 13's torque directions 0, 120 and
240 degrees therefore put the bellows at ``beta = 90, 210, 330`` degrees.  The plant, the LVDT
kinematics and the controller all use the tables below.
"""

from __future__ import annotations

import math
from typing import Final

#: Angular positions of bellows 1, 2, 3 around the finger axis [rad].  (A variable-length
#: tuple: mypyc cannot share a fixed-length tuple constant between compiled modules.)
BELLOWS_ANGLES_RAD: Final[tuple[float, ...]] = (
    math.radians(90.0),
    math.radians(210.0),
    math.radians(330.0),
)

_S32: Final = math.sqrt(3.0) / 2.0

#: Unit torque directions tau_i / (d F) of Eq. 13 and Eq. 30, body frame (x, y).
TORQUE_DIRECTIONS: Final[tuple[tuple[float, float], ...]] = (
    (1.0, 0.0),
    (-0.5, _S32),
    (-0.5, -_S32),
)

#: Number of bellows (and coils) per finger.
N_COILS: Final = 3


def torque_direction_of_bellows(beta_rad: float) -> tuple[float, float]:
    """Unit body-frame torque of a pushing force on the finger axis at angle ``beta``."""
    return (math.sin(beta_rad), -math.cos(beta_rad))


def actuator_torque(
    lever_arm_m: float, forces_n: tuple[float, float, float]
) -> tuple[float, float]:
    """Body-frame torque (x, y) [N m] of the three bellow forces [N] (Eq. 13)."""
    f1, f2, f3 = forces_n
    return (
        lever_arm_m * (f1 - 0.5 * f2 - 0.5 * f3),
        lever_arm_m * _S32 * (f2 - f3),
    )
