"""The daemon's side of the calibration file: what is in force, and writing a step.

The loop runs on the calibration loaded at start (``gripperd.compose.calibrated``); a
step ``gripperctl calibrate`` measures is merged into the file by the control process
(``calibrate`` command), checked against the configuration it was measured on, and
written atomically.  It takes effect at the next start: nothing changes under a running
loop.  docs/commissioning.md.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gripperd.calibration import file as calfile
from gripperd.calibration.file import CalibrationFile, Layout, Step
from gripperd.errors import ConfigError

#: Problems of a calibration over the configuration: ``(key, message)`` pairs.
Checker = Callable[[CalibrationFile], list[tuple[str, str]]]


@dataclass
class CalibrationStore:
    """The calibration file of one daemon: its path, what is in force, how to check one."""

    path: Path
    in_force: CalibrationFile | None  # loaded at start (None: none, or not loaded)
    layout: Layout
    config_sha256: str
    check: Checker
    max_pulse_level: float
    max_pulse_s: float
    effective: tuple[dict[str, Any], ...] = ()  # per finger, the maps and gains in force
    written: CalibrationFile | None = field(default=None)  # since start

    def status(self) -> dict[str, Any]:
        """The ``calibration`` object of ``status``."""
        return {
            "file": str(self.path),
            "in_force": self.in_force.describe() if self.in_force is not None else None,
            "written_since_start": self.written.describe() if self.written else None,
            "fingers": list(self.effective),
        }

    def store(self, step: Step, measured: Sequence[dict[str, Any] | None], summary: str) -> str:
        """Merge one step into the file and write it; the message for the reply.

        Raises ``ValueError`` (a bad value, named) or ``OSError`` (the file).
        """
        base = self.written if self.written is not None else self._on_disk()
        try:
            cal = calfile.updated(
                base,
                step,
                measured,
                summary,
                layout=self.layout,
                config_sha256=self.config_sha256,
                now_utc=calfile.utc_now(),
            )
        except ConfigError as exc:
            raise ValueError(str(exc).replace("<calibration>: ", "")) from None
        problems = self.check(cal)
        if problems:
            raise ValueError("; ".join(f"{key}: {text}" for key, text in problems))
        calfile.write(self.path, cal)
        self.written = cal
        return f"written to {self.path}; it takes effect when gripperd starts again"

    def _on_disk(self) -> CalibrationFile | None:
        """The file as it is now, if it holds on this layout (else a fresh one)."""
        try:
            cal = calfile.read(self.path)
        except ConfigError:
            return None
        if cal is None or calfile.layout_problem(cal.calibration.layout, self.layout):
            return None
        return cal
