"""The wiring check's pulses: one coil of one finger, bounded in level and time.

A ``pulse`` request, taken only while the daemon is *disabled*, makes the tick write
that coil (as an open-loop command) for a number of ticks and then the coils off
again.  The supervisor checks every one of those ticks as it checks control: a fault
latched, an e-stop, any state change ends the pulse with every coil off.
docs/commissioning.md.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from gripperd.daemon.commands import CommandError
from hal.types import COILS_PER_FINGER, N_FINGERS, CoilCommand

if TYPE_CHECKING:
    from gripperd.daemon.config import DaemonSetup
    from gripperd.loop.tick import ControlTick


class Pulse:
    """At most one pulse under way: its command and the ticks it has left."""

    __slots__ = ("_command", "_max_level", "_max_s", "_rate_hz", "left")

    def __init__(self, rate_hz: float, max_level: float, max_s: float) -> None:
        self._command = CoilCommand()
        self._rate_hz = rate_hz
        self._max_level = max_level
        self._max_s = max_s
        self.left = 0  # ticks of the pulse under way still to fire (0: none)

    @classmethod
    def of(cls, setup: DaemonSetup) -> Pulse | None:
        """The pulses of ``setup``'s calibration store (None: it has none)."""
        cal = setup.calibration
        if cal is None:
            return None
        return cls(setup.rate_hz, cal.max_pulse_level, cal.max_pulse_s)

    def start(self, tick: ControlTick, finger: int, coil: int, level: float, seconds: float) -> int:
        """Check the request against the limits and fire from the next tick: its ticks."""
        if self.left:
            raise CommandError("pulse: busy: a pulse is under way")
        if not 0 <= finger < N_FINGERS:
            raise CommandError(f"pulse: finger must be 0..{N_FINGERS - 1}, got {finger}")
        if not 1 <= coil <= COILS_PER_FINGER:
            raise CommandError(f"pulse: coil must be 1..{COILS_PER_FINGER} (a bellow), got {coil}")
        if not (math.isfinite(level) and 0.0 < level <= self._max_level):
            raise CommandError(
                f"pulse: level must be in (0, {self._max_level:g}] "
                f"(calibration.max_pulse_level), got {level:g}"
            )
        if not (math.isfinite(seconds) and 0.0 < seconds <= self._max_s):
            raise CommandError(
                f"pulse: seconds must be in (0, {self._max_s:g}] (calibration.max_pulse_s), "
                f"got {seconds:g}"
            )
        cmd = self._command
        cmd.all_off()
        cmd.coil[finger] = coil
        cmd.force_fraction[finger] = level
        self.left = max(1, round(seconds * self._rate_hz))
        tick.open_loop = cmd
        tick.enabled = True
        return self.left

    def after_tick(self, tick: ControlTick, go_on: bool, driving: bool) -> None:
        """Once per tick while a pulse is under way: count it; end it when done or
        when ``go_on`` is False (a fault, a state change).  ``driving``: whether the
        daemon's state drives the coils (an ``enable`` taken during the pulse)."""
        self.left -= 1
        if self.left <= 0 or not go_on:
            self.stop(tick, driving)

    def stop(self, tick: ControlTick, driving: bool) -> None:
        """No pulse: the tick back to what the daemon's state says (``driving``)."""
        self.left = 0
        self._command.all_off()
        tick.open_loop = None
        tick.enabled = driving
