"""Scenario files for ``gripperd simulate``: timed targets (closed loop) or coils (open loop).

Validated like the configuration (file:line:key errors).  The format, generated from the
declarations here: docs/scenario-format.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from gripperd.config.loader import load_file
from hal.keys import param

FingerSelector = Literal["all", 0, 1, 2]


@dataclass(frozen=True, slots=True)
class ScenarioEvent:
    """One timed event: a step target, the start of a circle, or an open-loop coil."""

    t_s: float = param(0.0, doc="Time of the event from the start", unit="s", ge=0)
    finger: FingerSelector = param("all", doc="Finger 0, 1, 2 or 'all'")
    alpha_deg: float | None = param(None, doc="Step target tilt", unit="deg", ge=0, lt=90)
    phi_deg: float | None = param(
        None, doc="Step target direction (or a circle's start)", unit="deg"
    )
    circle_alpha_deg: float | None = param(
        None, doc="Circle at this tilt, until the finger's next event", unit="deg", gt=0, lt=90
    )
    circle_period_s: float | None = param(
        None, doc="Time for one turn of the circle (negative: clockwise)", unit="s"
    )
    coil: int | None = param(None, doc="Open loop: coil to fire from t_s (0 = none)", ge=0, le=3)

    @property
    def kind(self) -> str:
        if self.coil is not None:
            return "coil"
        if self.circle_alpha_deg is not None:
            return "circle"
        return "step"

    def validate(self) -> list[tuple[str, str]]:
        kinds = [
            self.coil is not None,
            self.circle_alpha_deg is not None,
            self.alpha_deg is not None,
        ]
        if sum(kinds) != 1:
            return [("", "give exactly one of alpha_deg (+ phi_deg), circle_alpha_deg, coil")]
        if self.kind == "circle" and not self.circle_period_s:
            return [("circle_period_s", "a circle needs a non-zero circle_period_s")]
        return []

    def fingers(self) -> tuple[int, ...]:
        return (0, 1, 2) if self.finger == "all" else (int(self.finger),)


@dataclass(frozen=True, slots=True)
class Scenario:
    """A timed list of events for the three fingers."""

    duration_s: float = param(1.0, doc="Simulated time", unit="s", gt=0, le=3600)
    mode: Literal["closed_loop", "open_loop"] = param(
        "closed_loop", doc="'closed_loop': targets; 'open_loop': coil choices"
    )
    initial_pose_deg: tuple[tuple[float, float], ...] | None = param(
        None,
        doc="Initial [alpha, phi] of each finger (overrides hal.sim.initial_pose_deg)",
        unit="deg",
        length=3,
        inner_length=2,
    )
    events: tuple[ScenarioEvent, ...] = param((), doc="The timed events")

    def validate(self) -> list[tuple[str, str]]:
        problems: list[tuple[str, str]] = []
        for i, ev in enumerate(self.events):
            if self.mode == "open_loop" and ev.kind != "coil":
                problems.append((f"events[{i}]", "an open-loop scenario takes only coil events"))
            if self.mode == "closed_loop" and ev.kind == "coil":
                problems.append((f"events[{i}]", "coil events need mode: open_loop"))
        return problems

    def sorted_events(self) -> list[ScenarioEvent]:
        return sorted(self.events, key=lambda e: e.t_s)


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file, or raise ``ConfigError``."""
    return load_file(Scenario, path)
