"""One simulated finger: the rigid-body model of ``hal.model.dynamics`` plus coil lags.

The lags are integrated exactly, the mechanics by classical RK4 with the acceleration
written out in ``step`` for speed.  Method and accuracy: docs/design.md, *The simulated
gripper* (tests/test_sim_plant.py); cost: docs/benchmarks.md.
"""

from __future__ import annotations

import math

from hal.model.geometry import N_COILS, TORQUE_DIRECTIONS
from hal.model.params import FingerParams
from hal.sim.actuator import lag_decay

#: Magnitude below which a force [N], tilt [-] or rate [1/s] is flushed to zero: the
#: products of smaller ones underflow to subnormal floats, on which arithmetic is slow.
_TINY = 1e-75
_TINY_SQ = _TINY * _TINY


class FingerPlant:
    """One finger's mechanics and coil lags, advanced one control period per ``step``."""

    __slots__ = (
        "_bI",
        "_decay_half",
        "_decay_step",
        "_decay_tick",
        "_h",
        "_kI",
        "_substeps",
        "_ux",
        "_uy",
        "_wx",
        "_wy",
        "f1",
        "f2",
        "f3",
        "p1",
        "p2",
        "period_s",
        "v1",
        "v2",
    )

    def __init__(
        self,
        params: FingerParams,
        period_s: float,
        *,
        substeps: int = 1,
        lag_s: float = 1e-3,
        p: tuple[float, float] = (0.0, 0.0),
        v: tuple[float, float] = (0.0, 0.0),
        forces_n: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period must be > 0 s, got {period_s}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}")
        if lag_s < 0.0:
            raise ValueError(f"actuator lag must be >= 0 s, got {lag_s}")
        inertia = params.inertia_kgm2
        h = period_s / substeps
        self.period_s = period_s
        self._substeps = range(substeps)
        self._h = h
        self._kI = params.bending_stiffness_nm_per_rad / inertia
        self._bI = params.damping_nms_per_rad / inertia
        self._decay_half = lag_decay(0.5 * h, lag_s)
        self._decay_step = lag_decay(h, lag_s)
        self._decay_tick = lag_decay(period_s, lag_s)
        # Angular acceleration [1/s^2 per N] of each coil's force, indexed by coil 0..3
        # (0 = none): the body torque d F tau_i of Eq. 13 divided by I1.
        scale = params.lever_arm_m / inertia
        self._ux = (0.0, *(scale * d[0] for d in TORQUE_DIRECTIONS))
        self._uy = (0.0, *(scale * d[1] for d in TORQUE_DIRECTIONS))
        self._wx = self._ux[1:]
        self._wy = self._uy[1:]
        self.p1, self.p2, self.v1, self.v2 = 0.0, 0.0, 0.0, 0.0
        self.f1, self.f2, self.f3 = 0.0, 0.0, 0.0
        self.set_state(p, v, forces_n)

    # -- state ---------------------------------------------------------------------------------
    def set_state(
        self,
        p: tuple[float, float],
        v: tuple[float, float] = (0.0, 0.0),
        forces_n: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Set the tilt vector ``p``, its rate ``v`` [1/s] and the bellows' forces [N].

        A force may be negative: a coil wired reversed pulls its bellow (``hal.sim.fingers``).
        """
        if not math.hypot(p[0], p[1]) < 1.0:
            raise ValueError(f"tilt vector must have |p| < 1, got {p}")
        if len(forces_n) != N_COILS or not all(math.isfinite(f) for f in forces_n):
            raise ValueError(f"need {N_COILS} finite bellow forces [N], got {forces_n}")
        self.p1, self.p2 = float(p[0]), float(p[1])
        self.v1, self.v2 = float(v[0]), float(v[1])
        self.f1, self.f2, self.f3 = (float(f) for f in forces_n)

    @property
    def state(self) -> tuple[float, float, float, float]:
        """``(p1, p2, v1, v2)``: tilt vector [-] and its rate [1/s]."""
        return (self.p1, self.p2, self.v1, self.v2)

    @property
    def forces_n(self) -> tuple[float, float, float]:
        """The three bellows' (lagged) coil forces [N], by bellow (negative: pulled)."""
        return (self.f1, self.f2, self.f3)

    def acceleration_per_newton(self, coil: int) -> tuple[float, float]:
        """Body torque over ``I1`` [1/s^2 per N] of a unit force on ``coil`` (1..3)."""
        return (self._ux[coil], self._uy[coil])

    # -- dynamics --------------------------------------------------------------------------------
    def step(self, coil: int, force_n: float) -> None:  # noqa: PLR0915 - RK4 written out for speed
        """Advance one control period, ``coil`` (0 = none, 1..3) driven towards ``force_n`` [N].

        ``coil`` is the bellow driven.  ``force_n`` is >= 0 for a coil that pushes, as
        built; negative for one wired reversed, which pulls (``Actuators`` gives both).

        Raises ``ValueError`` (math domain error) if the finger leaves the hemisphere.
        """
        f1, f2, f3 = self.f1, self.f2, self.f3
        w1, w2, w3 = self._wx
        tx = w1 * f1 + w2 * f2 + w3 * f3  # lagged body torque / I1 [1/s^2] at t
        w1, w2, w3 = self._wy
        ty = w1 * f1 + w2 * f2 + w3 * f3
        gx = force_n * self._ux[coil]  # ... and its target
        gy = force_n * self._uy[coil]
        sqrt, asin = math.sqrt, math.asin
        kI, bI, h = self._kI, self._bI, self._h
        hh, h6 = 0.5 * h, h / 6.0
        p1, p2, v1, v2 = self.p1, self.p2, self.v1, self.v2
        for _ in self._substeps:
            e = self._decay_half
            mx, my = gx + (tx - gx) * e, gy + (ty - gy) * e  # lagged torque at t + h/2
            e = self._decay_step
            ex, ey = gx + (tx - gx) * e, gy + (ty - gy) * e  # ... and at t + h
            # stage 1: (p, v) at t
            r2 = p1 * p1 + p2 * p2
            c2 = 1.0 - r2
            c = sqrt(c2)
            r = sqrt(r2) or 1e-300
            pv = p1 * v1 + p2 * v2
            w = (
                (p1 * tx + p2 * ty) / (1.0 + c)
                + kI * c * asin(r) / r
                + v1 * v1
                + v2 * v2
                + pv * pv / c2
            )
            a1 = tx - p1 * w - bI * v1
            a2 = ty - p2 * w - bI * v2
            # stage 2: (p + h/2 v, v + h/2 a1) at t + h/2
            q1, q2 = p1 + hh * v1, p2 + hh * v2
            u1, u2 = v1 + hh * a1, v2 + hh * a2
            r2 = q1 * q1 + q2 * q2
            c2 = 1.0 - r2
            c = sqrt(c2)
            r = sqrt(r2) or 1e-300
            pv = q1 * u1 + q2 * u2
            w = (
                (q1 * mx + q2 * my) / (1.0 + c)
                + kI * c * asin(r) / r
                + u1 * u1
                + u2 * u2
                + pv * pv / c2
            )
            b1 = mx - q1 * w - bI * u1
            b2 = my - q2 * w - bI * u2
            # stage 3: (p + h/2 u, v + h/2 b) at t + h/2
            q1, q2 = p1 + hh * u1, p2 + hh * u2
            x1, x2 = v1 + hh * b1, v2 + hh * b2
            r2 = q1 * q1 + q2 * q2
            c2 = 1.0 - r2
            c = sqrt(c2)
            r = sqrt(r2) or 1e-300
            pv = q1 * x1 + q2 * x2
            w = (
                (q1 * mx + q2 * my) / (1.0 + c)
                + kI * c * asin(r) / r
                + x1 * x1
                + x2 * x2
                + pv * pv / c2
            )
            d1 = mx - q1 * w - bI * x1
            d2 = my - q2 * w - bI * x2
            # stage 4: (p + h x, v + h d) at t + h
            q1, q2 = p1 + h * x1, p2 + h * x2
            y1, y2 = v1 + h * d1, v2 + h * d2
            r2 = q1 * q1 + q2 * q2
            c2 = 1.0 - r2
            c = sqrt(c2)
            r = sqrt(r2) or 1e-300
            pv = q1 * y1 + q2 * y2
            w = (
                (q1 * ex + q2 * ey) / (1.0 + c)
                + kI * c * asin(r) / r
                + y1 * y1
                + y2 * y2
                + pv * pv / c2
            )
            p1, p2 = p1 + h6 * (v1 + 2.0 * (u1 + x1) + y1), p2 + h6 * (v2 + 2.0 * (u2 + x2) + y2)
            v1 += h6 * (a1 + 2.0 * (b1 + d1) + ex - q1 * w - bI * y1)
            v2 += h6 * (a2 + 2.0 * (b2 + d2) + ey - q2 * w - bI * y2)
            tx, ty = ex, ey
        if r2 < _TINY_SQ:  # a finger resting at the centre: keep its state out of subnormals
            p1, p2, v1, v2 = (x if not -_TINY < x < _TINY else 0.0 for x in (p1, p2, v1, v2))
        self.p1, self.p2, self.v1, self.v2 = p1, p2, v1, v2
        decay = self._decay_tick
        f1, f2, f3 = f1 * decay, f2 * decay, f3 * decay
        if coil == 1:
            f1 += force_n * (1.0 - decay)
        elif coil == 2:
            f2 += force_n * (1.0 - decay)
        elif coil:
            f3 += force_n * (1.0 - decay)
        # A coil left off decays to subnormal floats within a second: flush forces of
        # magnitude below 1e-75 N to zero.  A pushing coil's force (>= 0, the common case)
        # passes the first test alone; a reversed coil's (< 0) the second.
        tiny = _TINY
        self.f1 = f1 if f1 >= tiny or f1 <= -tiny else 0.0
        self.f2 = f2 if f2 >= tiny or f2 <= -tiny else 0.0
        self.f3 = f3 if f3 >= tiny or f3 <= -tiny else 0.0
