"""The model identification fits: the simulated gripper's plant, actuators and LVDTs.

``FingerModel.lvdt_m`` replays one finger's recorded coils through ``hal.sim.plant``'s
``FingerPlant`` (the sim's own RK4 and coil lag) with the sim's actuator semantics (a
command written in tick ``k`` acts over the period ending at read ``k + 1 + N``, N the
dead time in ticks; a coil's force is level x rated force x its gain) and returns the
three LVDT readings of ``hal.sim.sensor`` without noise and quantisation, from rest at
the straight finger.  tests/test_identify.py checks that it is the sim, to rounding.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Final

import numpy as np
from numpy.typing import NDArray

from hal.model.geometry import BELLOWS_ANGLES_RAD
from hal.model.lvdt import ExactInverse
from hal.model.params import FingerParams
from hal.sim.plant import FingerPlant

Array = NDArray[np.float64]

_SIN_COS: Final = tuple((math.sin(b), math.cos(b)) for b in BELLOWS_ANGLES_RAD)


@dataclass(frozen=True)
class PlantFigures:
    """What identification estimates of one finger (SI units)."""

    bending_stiffness_nm_per_rad: float
    damping_nms_per_rad: float
    coil_gains: tuple[float, float, float]
    actuator_lag_s: float


def lvdt_from_tilt_m(params: FingerParams, p1: Array, p2: Array) -> Array:
    """The three LVDT readings [m] (ticks, 3) of tilt vectors ``p1``, ``p2``, as
    ``hal.sim.sensor.LvdtArray.measure`` without noise and rounding."""
    d, h = params.lever_arm_m, params.joint_offset_m
    k = 2.0 * d * d / (1.0 + np.sqrt(np.maximum(0.0, 1.0 - p1 * p1 - p2 * p2)))
    out = np.empty((len(p1), 3))
    for i, (s, c) in enumerate(_SIN_COS):
        m = p1 * s - p2 * c
        n = m * (2.0 * h * d + k * m)
        out[:, i] = params.area_ratio * n / (np.sqrt(h * h + n) + h)
    return out


def tilt_from_lvdt(params: FingerParams, lvdt_m: Array, passes: int = 3) -> tuple[Array, Array]:
    """Tilt vectors from LVDT readings [m] (ticks, 3): ``hal.model.lvdt``'s exact inverse,
    row by row (for the figures and the plot, once per fit; the fit compares LVDTs)."""
    inverse = ExactInverse(params.lever_arm_m, params.joint_offset_m, passes)
    z = (lvdt_m / params.area_ratio).tolist()
    tilts = np.array([inverse.tilt(z1, z2, z3) for z1, z2, z3 in z]).reshape(-1, 2)
    return tilts[:, 0], tilts[:, 1]


class FingerModel:
    """One finger's recorded coils, replayed through the sim's plant for given figures."""

    def __init__(
        self,
        params: FingerParams,
        period_s: float,
        coil: NDArray[np.int64],
        *,
        force_level: float = 1.0,
        substeps: int = 1,
    ) -> None:
        self.params = params
        self.period_s = period_s
        self.substeps = substeps
        self.force_level = force_level
        self.coil = [int(c) for c in coil]
        self.ticks = len(self.coil)

    def tilt(self, figures: PlantFigures, dead_time_ticks: int) -> tuple[Array, Array]:
        """Tilt vector ``(p1, p2)`` at each row, from rest at row 0.

        Row ``j + 1`` is read after the period driven by the coil written in row
        ``j - N``.  A finger driven out of the hemisphere (absurd figures) stays where it
        left; the fit sees a large residual.
        """
        params = dataclasses.replace(
            self.params,
            bending_stiffness_nm_per_rad=figures.bending_stiffness_nm_per_rad,
            damping_nms_per_rad=figures.damping_nms_per_rad,
        )
        plant = FingerPlant(
            params, self.period_s, substeps=self.substeps, lag_s=figures.actuator_lag_s
        )
        rated = self.force_level * self.params.coil_force_n
        g1, g2, g3 = figures.coil_gains
        force = (0.0, rated * g1, rated * g2, rated * g3)
        n = self.ticks
        due = [0] * dead_time_ticks + self.coil[: max(0, n - 1 - dead_time_ticks)]
        p1 = [0.0] * n
        p2 = [0.0] * n
        first = next((j for j, c in enumerate(due) if c), n - 1)  # at rest until then
        step = plant.step
        j = first
        try:
            for j in range(first, n - 1):
                c = due[j]
                step(c, force[c])
                p1[j + 1] = plant.p1
                p2[j + 1] = plant.p2
        except ValueError:  # left the hemisphere
            p1[j + 1 :] = [p1[j]] * (n - 1 - j)
            p2[j + 1 :] = [p2[j]] * (n - 1 - j)
        return np.asarray(p1), np.asarray(p2)

    def lvdt_m(self, figures: PlantFigures, dead_time_ticks: int) -> Array:
        """The three LVDT readings [m] (ticks, 3) the model gives for ``figures``."""
        p1, p2 = self.tilt(figures, dead_time_ticks)
        return lvdt_from_tilt_m(self.params, p1, p2)
