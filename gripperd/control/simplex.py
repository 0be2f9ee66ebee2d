"""The simplex switching logic of Eq. 28-30: one coil per finger, chosen by a cone test.

Region ``Omega_i`` (the cone spanned by ``tau_j`` and ``tau_k``) is the 120-degree sector
centred on ``-tau_i``, so ``s* in Omega_i`` is the same as ``i = argmin_j s*^T tau_j``
(docs/design.md), and firing coil ``i`` gives ``s*^T tau_i <= -|s*| |tau_i| / 2``.  Coil gain
errors scale the ``tau_i`` but not their directions, so the regions are exact with unit
directions.
"""

from __future__ import annotations

import math
from typing import Final

from hal.model.geometry import TORQUE_DIRECTIONS

_S32: Final = math.sqrt(3.0) / 2.0
assert TORQUE_DIRECTIONS == ((1.0, 0.0), (-0.5, _S32), (-0.5, -_S32))


def select_coil(sx: float, sy: float, deadband: float = 0.0) -> int:
    """Coil 1, 2 or 3 whose torque direction makes ``s*^T tau`` smallest; 0 if ``|s*| <= deadband``.

    ``(sx, sy)`` is ``s*`` in the body torque plane.  Ties (on a region boundary) go to the
    lower coil number, so the choice is a function of ``s*``.  ``s* = 0`` fires nothing, and
    so does a NaN (every comparison with NaN is false, which would otherwise pick coil 3).
    """
    if sx != sx or sy != sy:  # noqa: PLR0124 - the cheapest NaN test; an invalid reading: no coil
        return 0
    if deadband > 0.0:
        if sx * sx + sy * sy <= deadband * deadband:
            return 0
    elif sx == 0.0 and sy == 0.0:
        return 0
    d1 = sx
    d2 = -0.5 * sx + _S32 * sy
    d3 = -0.5 * sx - _S32 * sy
    if d1 <= d2 and d1 <= d3:
        return 1
    if d2 <= d3:
        return 2
    return 3


def region_of(sx: float, sy: float) -> int:
    """Eq. 28 literally: the ``i`` with ``s* = lambda_j tau_j + lambda_k tau_k``, lambdas >= 0.

    Solves the 2x2 system for each pair; used to test ``select_coil`` against the paper's
    definition.  Returns 0 for ``s* = 0``.
    """
    if sx == 0.0 and sy == 0.0:
        return 0
    for i in range(3):
        j, k = [n for n in range(3) if n != i]
        (ajx, ajy), (akx, aky) = TORQUE_DIRECTIONS[j], TORQUE_DIRECTIONS[k]
        det = ajx * aky - akx * ajy
        lj = (sx * aky - akx * sy) / det
        lk = (ajx * sy - sx * ajy) / det
        if lj >= -1e-12 and lk >= -1e-12:
            return i + 1
    raise AssertionError("the three cones cover the plane")
