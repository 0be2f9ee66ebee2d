"""Applying a scenario's timed events to the controller, tick by tick.

Shared by the batch simulation and by ``gripperd run --scenario``, so that a scenario
means the same thing on the simulated gripper, over CAN and on the hardware.
"""

from __future__ import annotations

import math

from gripperd.control.gripper import GripperController
from gripperd.scenario.format import Scenario, ScenarioEvent
from hal.model.kinematics import tilt_from_polar
from hal.types import N_FINGERS, CoilCommand


class ScenarioDriver:
    """The scenario's targets per finger, applied at their times (steps and circles).

    ``target[f]`` is finger ``f``'s commanded tilt vector (a step's target or the circle's
    current point) and ``step_times[f]`` the times its target changed.  Open-loop coil
    events write the command directly.
    """

    def __init__(self, scenario: Scenario, controller: GripperController) -> None:
        self._controller = controller
        self._events = scenario.sorted_events()
        self._next = 0
        self.circle: list[ScenarioEvent | None] = [None] * N_FINGERS
        self.target = [[0.0, 0.0] for _ in range(N_FINGERS)]
        self.step_times: list[list[float]] = [[] for _ in range(N_FINGERS)]

    def start(self) -> None:
        """Take each finger's current reference (its held pose) as its first target."""
        for f, fc in enumerate(self._controller.fingers):
            self.target[f] = [fc.reference.p1, fc.reference.p2]

    def apply(self, t_s: float, command: CoilCommand) -> None:
        """Apply what is due at ``t_s``: new events, and the circles' moving targets."""
        if self.pending(t_s):
            for ev in self.due(t_s):
                _apply_event(ev, self._controller, command, self)
        for f in range(N_FINGERS):
            circle = self.circle[f]
            if circle is not None:
                q1, q2, w1, w2 = _circle_point(circle, t_s)
                self._controller.set_target_tilt(f, q1, q2, w1, w2)
                self.target[f] = [q1, q2]

    def pending(self, t_s: float) -> bool:
        """Whether an event is due at ``t_s`` (cheap: checked every tick)."""
        events = self._events
        return self._next < len(events) and events[self._next].t_s <= t_s + 1e-12

    def due(self, t_s: float) -> list[ScenarioEvent]:
        out = []
        while self._next < len(self._events) and self._events[self._next].t_s <= t_s + 1e-12:
            out.append(self._events[self._next])
            self._next += 1
        return out


def _circle_point(ev: ScenarioEvent, t_s: float) -> tuple[float, float, float, float]:
    assert ev.circle_alpha_deg is not None
    assert ev.circle_period_s is not None
    r = math.sin(math.radians(ev.circle_alpha_deg))
    w = 2.0 * math.pi / ev.circle_period_s
    ang = math.radians(ev.phi_deg or 0.0) + w * (t_s - ev.t_s)
    c, s = math.cos(ang), math.sin(ang)
    return (r * c, r * s, -r * w * s, r * w * c)


def _apply_event(
    ev: ScenarioEvent, controller: GripperController, cmd: CoilCommand, targets: ScenarioDriver
) -> None:
    for f in ev.fingers():
        if ev.kind == "coil":
            assert ev.coil is not None
            cmd.coil[f] = ev.coil
            cmd.force_fraction[f] = 1.0
        elif ev.kind == "circle":
            targets.circle[f] = ev
            targets.step_times[f].append(ev.t_s)
        else:
            assert ev.alpha_deg is not None
            targets.circle[f] = None
            controller.set_target_deg(f, ev.alpha_deg, ev.phi_deg or 0.0)
            targets.target[f] = list(
                tilt_from_polar(math.radians(ev.alpha_deg), math.radians(ev.phi_deg or 0.0))
            )
            targets.step_times[f].append(ev.t_s)
