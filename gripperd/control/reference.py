"""Reference generation in the tilt plane: targets become feasible, continuous references.

A second-order reference follows each target with bounded speed and acceleration, on
(nearly) straight lines in the tilt plane, so a path through the centre (alpha = 0) has no
jump: there is no phi in it.  docs/design.md, *The straight finger*.
"""

from __future__ import annotations

import math

from gripperd.control.config import ReferenceConfig


class TiltReference:
    """Reference ``p*, pdot*, pddot*`` for one finger, advanced one tick per ``step()``."""

    __slots__ = (
        "_a_max",
        "_dt",
        "_k",
        "_v_max",
        "a1",
        "a2",
        "p1",
        "p2",
        "target_p1",
        "target_p2",
        "target_v1",
        "target_v2",
        "v1",
        "v2",
    )

    def __init__(self, cfg: ReferenceConfig, period_s: float) -> None:
        self._dt = period_s
        self._v_max = cfg.max_speed_rad_s
        self._a_max = cfg.max_accel_rad_s2
        # Deadbeat velocity tracking needs k dt < 1 to arrive without overshoot.
        self._k = min(cfg.approach_gain_per_s, 0.5 / period_s)
        self.p1 = self.p2 = self.v1 = self.v2 = self.a1 = self.a2 = 0.0
        self.target_p1 = self.target_p2 = self.target_v1 = self.target_v2 = 0.0

    def reset(self, p1: float, p2: float) -> None:
        """At rest at ``p``, with ``p`` as the target (hold the current pose)."""
        self.p1, self.p2 = p1, p2
        self.v1 = self.v2 = self.a1 = self.a2 = 0.0
        self.set_target(p1, p2)

    def set_target(self, p1: float, p2: float, v1: float = 0.0, v2: float = 0.0) -> None:
        """Move towards tilt ``p`` (moving at ``v`` [1/s], for trajectories)."""
        self.target_p1, self.target_p2 = p1, p2
        self.target_v1, self.target_v2 = v1, v2

    def step(self) -> None:
        """Advance the reference by one period."""
        e1 = self.target_p1 - self.p1
        e2 = self.target_p2 - self.p2
        if e1 == 0.0 and e2 == 0.0 and self.v1 == self.target_v1 and self.v2 == self.target_v2:
            self.a1 = self.a2 = 0.0  # holding a fixed target (or riding a target exactly)
            self.p1 += self.v1 * self._dt
            self.p2 += self.v2 * self._dt
            return
        dt = self._dt
        dist = math.sqrt(e1 * e1 + e2 * e2)
        a_max = self._a_max
        if dist > 0.0:
            speed = min(self._v_max, math.sqrt(2.0 * a_max * dist), self._k * dist)
            w1 = self.target_v1 + e1 / dist * speed
            w2 = self.target_v2 + e2 / dist * speed
        else:
            w1, w2 = self.target_v1, self.target_v2
        a1 = (w1 - self.v1) / dt
        a2 = (w2 - self.v2) / dt
        a = math.sqrt(a1 * a1 + a2 * a2)
        if a > a_max:
            a1 *= a_max / a
            a2 *= a_max / a
        self.p1 += (self.v1 + 0.5 * a1 * dt) * dt
        self.p2 += (self.v2 + 0.5 * a2 * dt) * dt
        self.v1 += a1 * dt
        self.v2 += a2 * dt
        self.a1, self.a2 = a1, a2
        # Snap onto a fixed target once within rounding, so that holding costs nothing.
        if (
            self.target_v1 == 0.0
            and self.target_v2 == 0.0
            and abs(self.target_p1 - self.p1) < 1e-12
            and abs(self.target_p2 - self.p2) < 1e-12
            and abs(self.v1) < 1e-9
            and abs(self.v2) < 1e-9
        ):
            self.p1, self.p2 = self.target_p1, self.target_p2
            self.v1 = self.v2 = 0.0

    @property
    def settled(self) -> bool:
        """The reference has reached a fixed target and stopped."""
        e1 = self.target_p1 - self.p1
        e2 = self.target_p2 - self.p2
        return e1 * e1 + e2 * e2 < 1e-18 and self.v1 * self.v1 + self.v2 * self.v2 < 1e-12
