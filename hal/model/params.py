"""Physical parameters of one finger, SI units.  Defaults are documented in config/README.md."""

from __future__ import annotations

import math
from dataclasses import dataclass

from hal.keys import param


@dataclass(frozen=True, slots=True)
class FingerParams:
    """Mechanical, hydraulic and sensing parameters of one finger.

    The finger is a stick of mass ``mass_kg`` and length ``length_m`` on a cardan joint
    (Eq. 8-9: ``I1 = I2 = m l^2 / 3``, ``I3 = 0``).  The three bellows sit on a circle of
    radius ``lever_arm_m`` (``d`` of Eq. 13) and run from the joint's plane up to the tip
    plate, ``joint_offset_m`` above the joint (so their rest length is ``joint_offset_m``).
    """

    mass_kg: float = param(0.15, doc="Mass of the finger (Eq. 9's m)", unit="kg", ge=1e-3, le=10)
    length_m: float = param(
        0.10, doc="Length of the finger stick (Eq. 9's l)", unit="m", ge=1e-3, le=1
    )
    lever_arm_m: float = param(
        0.015, doc="Radius of the bellows' circle (Eq. 13's d)", unit="m", ge=1e-3, le=0.2
    )
    joint_offset_m: float = param(
        0.050,
        doc="Height of the tip plate above the cardan joint (bellows rest length)",
        unit="m",
        ge=1e-3,
        le=0.5,
    )
    bending_stiffness_nm_per_rad: float = param(
        0.15,
        doc="Bellows' restoring torque towards the straight finger, per radian of alpha",
        unit="N m/rad",
        ge=0,
        le=100,
    )
    damping_nms_per_rad: float = param(
        0.004,
        doc="Oil's viscous damping of the tip's angular velocity",
        unit="N m s/rad",
        ge=0,
        le=10,
    )
    coil_force_n: float = param(
        20.0,
        doc="Force of one voice coil when fired at full level (Eq. 30's F)",
        unit="N",
        gt=0,
        le=1000,
    )
    area_ratio: float = param(
        1.5,
        doc="Control-bellow (LVDT) displacement per finger-bellow displacement",
        unit="",
        ge=0.01,
        le=100,
    )
    lvdt_counts_per_m: float = param(
        2.0e6,
        doc="LVDT sensitivity: counts per metre of linear-motor displacement",
        unit="counts/m",
        ge=1e3,
        le=1e10,
    )

    @property
    def inertia_kgm2(self) -> float:
        """Transverse moment of inertia ``I1 = m l^2 / 3`` [kg m^2] (Eq. 9)."""
        return self.mass_kg * self.length_m**2 / 3.0

    @property
    def coil_torque_nm(self) -> float:
        """Magnitude ``d F`` [N m] of each simplex torque vector (Eq. 30)."""
        return self.lever_arm_m * self.coil_force_n

    @property
    def coil_acceleration_rad_s2(self) -> float:
        """Angular acceleration ``d F / I1`` [rad/s^2] one coil gives the straight finger."""
        return self.coil_torque_nm / self.inertia_kgm2

    def max_alpha_for_authority_rad(self, torque_fraction: float = 1.0) -> float:
        """Largest alpha at which the elastic load stays below half the weakest coil's
        torque, ``torque_fraction`` of ``coil_torque_nm`` (its level times its gain).

        The simplex switching needs ``|tau_i| / 2 > |xi|`` (docs/design.md); the static part of
        ``xi`` is the restoring torque, so beyond this tilt a held pose cannot be guaranteed.
        """
        if self.bending_stiffness_nm_per_rad <= 0.0:
            return math.pi / 2.0
        half = 0.5 * self.coil_torque_nm * torque_fraction
        return min(math.pi / 2.0, half / self.bending_stiffness_nm_per_rad)
