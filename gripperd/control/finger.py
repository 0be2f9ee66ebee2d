"""One finger's controller: LVDTs in, one coil out, per tick.  Pure: no I/O, no clock.

Per tick: (optional) LVDT input filter -> tilt vector from the LVDTs -> reference step ->
differentiators -> sliding vector -> torque plane -> simplex coil choice.

``tilt`` coordinates (default, docs/design.md): ``sigma = pdot - pdot* + c (p - p*)``
[+ ``k_i int(p - p*)``], mapped to the torque plane by ``G(p)``; smooth through alpha = 0.

``polar`` coordinates (the paper, Eq. 14 and 23): ``s = (alpha_dot - alpha_dot*) +
c (alpha - alpha*)``, likewise for phi, and ``s* = J*(alpha, phi) s``.  Alpha is signed
along continuous lifts (``gripperd.control.polar``) so the centre does not make phi jump,
but phi's noise still grows as 1 / sin(alpha) there: it is kept for comparison.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from gripperd.control.polar import PolarLift
from gripperd.control.reference import TiltReference
from gripperd.control.simplex import select_coil
from gripperd.estimation.config import scaled_for_phi
from gripperd.estimation.differentiators import make_differentiator
from gripperd.estimation.input_filter import LowPass
from hal.model.kinematics import tilt_rate_from_polar
from hal.model.lvdt import ExactInverse, tilt_from_bellows

if TYPE_CHECKING:
    from gripperd.control.config import ControlConfig, ReferenceConfig
    from gripperd.estimation.config import EstimatorConfig, InputFilterConfig
    from hal.model.params import FingerParams


class FingerController:
    """The simplex sliding-mode controller of one finger."""

    def __init__(
        self,
        finger: FingerParams,
        control: ControlConfig,
        reference: ReferenceConfig,
        estimator: EstimatorConfig,
        input_filter: InputFilterConfig,
    ) -> None:
        dt = control.period_s
        self._dt = dt
        self._polar = control.coordinates == "polar"
        self._c = control.c_per_s
        self._ki = control.integral_gain_per_s2
        self._i_limit = control.integral_limit_s
        self._deadband = control.deadband_per_s
        self._exact = control.lvdt_inverse == "exact"
        self._inverse = ExactInverse(
            finger.lever_arm_m, finger.joint_offset_m, control.lvdt_exact_passes
        )
        self._d = finger.lever_arm_m
        self._h = finger.joint_offset_m
        self._inv_area_ratio = 1.0 / finger.area_ratio
        self.reference = TiltReference(reference, dt)
        self._filters = tuple(LowPass(input_filter, dt) for _ in range(3))
        self._filtered = input_filter.enabled
        self._diff1 = make_differentiator(estimator, dt)
        # In polar mode the second coordinate is phi, whose second derivative is larger.
        est2 = scaled_for_phi(estimator) if self._polar else estimator
        self._diff2 = make_differentiator(est2, dt)
        self._lift = PolarLift()
        self._lift_ref = PolarLift()
        self._i1 = self._i2 = 0.0
        #: Measured tilt vector of the last tick, and its estimated rate [1/s].
        self.p1 = self.p2 = 0.0
        self.v1 = self.v2 = 0.0
        #: The sliding vector in the torque plane (s*) of the last tick.
        self.sx = self.sy = 0.0
        #: The coil chosen at the last tick (0 = none).
        self.coil = 0

    # -- set-up ------------------------------------------------------------------------------
    def _tilt(self, z1: float, z2: float, z3: float) -> tuple[float, float]:
        if self._filtered:
            f1, f2, f3 = self._filters
            z1 = f1.update(z1)
            z2 = f2.update(z2)
            z3 = f3.update(z3)
        k = self._inv_area_ratio
        z1 *= k
        z2 *= k
        z3 *= k
        if self._exact:
            return self._inverse.tilt(z1, z2, z3)
        return tilt_from_bellows(self._d, z1, z2, z3)

    def reset(self, z1: float, z2: float, z3: float) -> None:
        """Start from the measured pose, at rest, holding it as the target."""
        for flt, z in zip(self._filters, (z1, z2, z3), strict=True):
            flt.reset(z)
        p1, p2 = self._tilt(z1, z2, z3)
        self.p1, self.p2 = p1, p2
        self.reference.reset(p1, p2)
        self._lift.reset(p1, p2)
        self._lift_ref.reset(p1, p2, self._lift.phi)
        if self._polar:
            self._diff1.reset(self._lift.alpha)
            self._diff2.reset(self._lift.phi)
        else:
            self._diff1.reset(p1)
            self._diff2.reset(p2)
        self._i1 = self._i2 = 0.0
        self.v1 = self.v2 = 0.0
        self.sx = self.sy = 0.0
        self.coil = 0

    def set_target(self, p1: float, p2: float, v1: float = 0.0, v2: float = 0.0) -> None:
        """Move to the tilt vector ``p`` (optionally moving at ``v`` [1/s])."""
        self.reference.set_target(p1, p2, v1, v2)

    # -- per tick ----------------------------------------------------------------------------
    def step(self, z1: float, z2: float, z3: float) -> int:
        """One tick: LVDT displacements [m] in, coil (0 none, 1..3) out."""
        p1, p2 = self._tilt(z1, z2, z3)
        self.p1, self.p2 = p1, p2
        ref = self.reference
        ref.step()
        if self._polar:
            sx, sy = self._polar_sliding(p1, p2)
        else:
            sx, sy = self._tilt_sliding(p1, p2)
        self.sx, self.sy = sx, sy
        coil = select_coil(sx, sy, self._deadband)
        self.coil = coil
        return coil

    def _integrate(self, e1: float, e2: float) -> tuple[float, float]:
        if self._ki == 0.0:
            return (0.0, 0.0)
        lim = self._i_limit
        i1 = min(lim, max(-lim, self._i1 + e1 * self._dt))
        i2 = min(lim, max(-lim, self._i2 + e2 * self._dt))
        self._i1, self._i2 = i1, i2
        return (self._ki * i1, self._ki * i2)

    def _tilt_sliding(self, p1: float, p2: float) -> tuple[float, float]:
        ref = self.reference
        v1 = self._diff1.update(p1)
        v2 = self._diff2.update(p2)
        self.v1, self.v2 = v1, v2
        e1 = p1 - ref.p1
        e2 = p2 - ref.p2
        j1, j2 = self._integrate(e1, e2)
        c = self._c
        s1 = v1 - ref.v1 + c * e1 + j1
        s2 = v2 - ref.v2 + c * e2 + j2
        # s* = G(p) sigma, G = I + p p^T / (cos a (1 + cos a))
        ca = math.sqrt(max(1e-12, 1.0 - p1 * p1 - p2 * p2))
        k = (p1 * s1 + p2 * s2) / (ca * (1.0 + ca))
        return (s1 + k * p1, s2 + k * p2)

    def _polar_sliding(self, p1: float, p2: float) -> tuple[float, float]:
        ref = self.reference
        lift = self._lift
        lift.update(p1, p2)
        alpha_dot = self._diff1.update(lift.alpha)
        phi_dot = self._diff2.update(lift.phi)
        self.v1, self.v2 = tilt_rate_from_polar(lift.alpha, lift.phi, alpha_dot, phi_dot)
        lref = self._lift_ref
        lref.update(ref.p1, ref.p2)
        alpha_ref_dot, phi_ref_dot = lref.rates(ref.v1, ref.v2)
        # Express the measurement on the reference's branch: phi within pi/2 of phi*.
        k = round((lref.phi - lift.phi) / math.pi)
        alpha, phi = lift.alpha, lift.phi + k * math.pi
        if k % 2:
            alpha, alpha_dot = -alpha, -alpha_dot
        e1 = alpha - lref.alpha
        e2 = phi - lref.phi
        j1, j2 = self._integrate(e1, e2)
        c = self._c
        s1 = alpha_dot - alpha_ref_dot + c * e1 + j1
        s2 = phi_dot - phi_ref_dot + c * e2 + j2
        # s* = J*(alpha, phi) s  (Eq. 23)
        sa = math.sin(alpha)
        cf, sf = math.cos(phi), math.sin(phi)
        return (cf * s1 - sa * sf * s2, sf * s1 + sa * cf * s2)
