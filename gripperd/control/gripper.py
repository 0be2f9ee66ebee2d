"""The three fingers' controllers behind one call per tick."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from gripperd.control.finger import FingerController
from gripperd.errors import GripperdError
from hal.model.kinematics import tilt_angle, tilt_from_polar
from hal.types import N_FINGERS, CoilCommand, Measurement

if TYPE_CHECKING:
    from gripperd.control.config import ControlConfig, ReferenceConfig
    from gripperd.estimation.config import EstimatorConfig, InputFilterConfig
    from hal.model.params import FingerParams


class TargetError(GripperdError, ValueError):
    """A target the gripper must not be sent to (bad finger, outside the envelope)."""


class GripperController:
    """Three independent finger controllers (Section 3: the free-motion problem separates)."""

    def __init__(
        self,
        finger: FingerParams,
        control: ControlConfig,
        reference: ReferenceConfig,
        estimator: EstimatorConfig,
        input_filter: InputFilterConfig,
        coil_gains: Sequence[Sequence[float]] | None = None,
    ) -> None:
        """``coil_gains[f][b]``: the identified force of finger ``f``'s bellow ``b + 1``
        coil relative to the rated one (``fingers:``); None: all equal."""
        self.fingers = tuple(
            FingerController(finger, control, reference, estimator, input_filter)
            for _ in range(N_FINGERS)
        )
        self._force_fraction = control.force_fraction
        #: Per finger, the force level of no coil and of bellows 1, 2, 3's coils.
        self._levels = coil_levels(
            control.force_fraction, coil_gains if control.coil_compensation else None
        )
        self._max_alpha_rad = math.radians(reference.max_alpha_deg)
        self._max_alpha_deg = reference.max_alpha_deg

    def reset(self, m: Measurement) -> None:
        """Start every finger from the measured pose, holding it."""
        z = m.lvdt_m
        for f, fc in enumerate(self.fingers):
            fc.reset(z[3 * f], z[3 * f + 1], z[3 * f + 2])

    def check_target_deg(self, finger: int, alpha_deg: float, phi_deg: float) -> None:
        """Raise ``TargetError`` if ``set_target_deg`` would refuse this target."""
        self._check_finger(finger)
        if not (math.isfinite(alpha_deg) and math.isfinite(phi_deg)):
            raise TargetError(f"target must be finite, got alpha={alpha_deg}, phi={phi_deg}")
        self._check_envelope(math.radians(abs(alpha_deg)), f"alpha {alpha_deg:g} deg")

    def set_target_deg(self, finger: int, alpha_deg: float, phi_deg: float) -> None:
        """Send ``finger`` (0-based) to ``(alpha, phi)`` in degrees; refuse bad targets."""
        self.check_target_deg(finger, alpha_deg, phi_deg)
        p1, p2 = tilt_from_polar(math.radians(alpha_deg), math.radians(phi_deg))
        self.fingers[finger].set_target(p1, p2)

    def follow_measured(self) -> None:
        """Every finger's reference and target at its measured pose, at rest (control off).

        While the coils are off the fingers move by themselves (the bellows relax); this
        keeps what the status shows, and what enabling holds, at the pose they are in.
        """
        for fc in self.fingers:
            fc.reference.reset(fc.p1, fc.p2)

    def set_target_tilt(
        self, finger: int, p1: float, p2: float, v1: float = 0.0, v2: float = 0.0
    ) -> None:
        """Send ``finger`` to the tilt vector ``p`` (moving at ``v``), inside the envelope."""
        self._check_finger(finger)
        self._check_envelope(tilt_angle(p1, p2), f"tilt ({p1:.4f}, {p2:.4f})")
        self.fingers[finger].set_target(p1, p2, v1, v2)

    def _check_envelope(self, alpha_rad: float, what: str) -> None:
        """The one envelope rule, for both kinds of target; an unknown (NaN) one is out."""
        if not alpha_rad <= self._max_alpha_rad + 1e-12:
            raise TargetError(
                f"{what} is outside the envelope "
                f"(reference.max_alpha_deg = {self._max_alpha_deg:g})"
            )

    @staticmethod
    def _check_finger(finger: int) -> None:
        if not 0 <= finger < N_FINGERS:
            raise TargetError(f"finger must be 0..{N_FINGERS - 1}, got {finger}")

    def step(self, m: Measurement, command: CoilCommand) -> None:
        """One tick for the three fingers: fill ``command`` from ``m``."""
        z = m.lvdt_m
        f0, f1, f2 = self.fingers
        coil = command.coil
        coil[0] = f0.step(z[0], z[1], z[2])
        coil[1] = f1.step(z[3], z[4], z[5])
        coil[2] = f2.step(z[6], z[7], z[8])
        ff, levels = command.force_fraction, self._levels
        ff[0] = levels[coil[0]]
        ff[1] = levels[4 + coil[1]]
        ff[2] = levels[8 + coil[2]]


def weakest_torque_fraction(
    force_fraction: float, gains: Sequence[float], compensation: bool
) -> float:
    """The weakest coil's torque as a fraction of the rated one: compensated, the torque
    every coil gives (``coil_levels``); otherwise the weakest coil at ``force_fraction``.
    The reaching condition is checked against it (gripperd.schema)."""
    if compensation:
        return min(force_fraction, *gains)
    return force_fraction * min(gains)


def coil_levels(force_fraction: float, coil_gains: Sequence[Sequence[float]] | None) -> list[float]:
    """Per finger ``[level of no coil, of bellow 1's coil, 2's, 3's]``, flattened: with
    gains, each coil fires at the level that gives the torque of ``force_fraction`` of
    the rated force, or, where the weakest coil cannot reach it, the weakest coil's
    full torque: the three torques are equal (docs/commissioning.md, Coil-gain
    compensation)."""
    levels: list[float] = []
    for f in range(N_FINGERS):
        gains = (1.0, 1.0, 1.0) if coil_gains is None else coil_gains[f]
        torque = weakest_torque_fraction(force_fraction, gains, compensation=True)
        levels += [force_fraction, *(torque / g for g in gains)]
    return levels
