"""Configuration of the controller (``control:``) and of the reference (``reference:``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hal.keys import param


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """The simplex sliding-mode controller (Eq. 14, 23, 28-30)."""

    rate_hz: float = param(
        2000.0,
        doc="Control loop rate: one read, control and write per tick",
        unit="Hz",
        ge=100,
        le=20000,
    )
    coordinates: Literal["tilt", "polar"] = param(
        "tilt",
        doc="Sliding coordinates: 'tilt' (tilt vector p, works through alpha = 0, the rest "
        "pose) or 'polar' (the paper's (alpha, phi), for comparison)",
    )
    c_per_s: float = param(
        60.0,
        doc="Slope c of the sliding surface s = e_dot + c e (Eq. 14)",
        unit="1/s",
        gt=0,
        le=1000,
    )
    integral_gain_per_s2: float = param(
        0.0,
        doc="Integral term k_i: s = e_dot + c e + k_i int(e); 0 turns it off",
        unit="1/s^2",
        ge=0,
        le=1e6,
    )
    integral_limit_s: float = param(
        0.002,
        doc="Bound on each component of int(e) (anti-windup)",
        unit="s (rad s)",
        gt=0,
        le=1,
    )
    lvdt_inverse: Literal["closed_form", "exact"] = param(
        "exact",
        doc="LVDT -> tilt: 'closed_form' p = 2/(3d) B z (0.1 deg off at 30 deg) or 'exact' "
        "(the exact bellows geometry, see lvdt_exact_passes)",
    )
    lvdt_exact_passes: int = param(
        1,
        doc="Refinement passes of the exact LVDT inverse (1: 9e-4 deg off at 30 deg, 2: 7e-6 deg)",
        ge=1,
        le=5,
    )
    force_fraction: float = param(
        1.0, doc="Force level of a fired coil, as a fraction of finger.coil_force_n", gt=0, le=1
    )
    coil_compensation: bool = param(
        True,
        doc="Fire each coil at the force level that equalises the three torques, from "
        "fingers[f].coil_gains (the weakest coil at force_fraction, the others lower)",
    )
    deadband_per_s: float = param(
        0.0,
        doc="No coil fires while |s*| is below this (0: always one coil)",
        unit="1/s",
        ge=0,
        le=1000,
    )

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True, slots=True)
class ReferenceConfig:
    """Reference generation: targets become feasible (position, velocity, acceleration)."""

    max_speed_rad_s: float = param(
        4.0, doc="Largest speed of the reference tip direction", unit="rad/s", gt=0, le=100
    )
    max_accel_rad_s2: float = param(
        120.0,
        doc="Largest acceleration of the reference tip direction",
        unit="rad/s^2",
        gt=0,
        le=1e5,
    )
    approach_gain_per_s: float = param(
        150.0,
        doc="Rate of the final exponential approach to a target",
        unit="1/s",
        gt=0,
        le=1e4,
    )
    max_alpha_deg: float = param(
        30.0, doc="Envelope: targets with a larger tilt are refused", unit="deg", gt=0, lt=90
    )
