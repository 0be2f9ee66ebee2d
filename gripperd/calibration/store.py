"""The daemon's side of the calibration file: what is in force, and writing a step.

The loop runs on the calibration loaded at start (``gripperd.compose.calibrated``); a
step ``gripperctl calibrate`` measures is merged into the file by the control process
(``calibrate`` command), checked against the configuration it was measured on, and
written atomically.  It takes effect at the next start: nothing changes under a running
loop.  docs/commissioning.md.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gripperd.calibration import file as calfile
from gripperd.calibration.file import CalibrationFile, Layout, Step
from gripperd.errors import ConfigError

#: The name and line of the text built to check a step, which nobody sees.
_UNSEEN_SOURCE = re.compile(r"<calibration>(:\d+)?: ")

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
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def status(self) -> dict[str, Any]:
        """The ``calibration`` object of ``status``."""
        return {
            "file": str(self.path),
            "in_force": self.in_force.describe() if self.in_force is not None else None,
            "written_since_start": self.written.describe() if self.written else None,
            "fingers": list(self.effective),
        }

    def store(self, step: Step, measured: Sequence[dict[str, Any] | None], summary: str) -> str:
        """Merge one step into the calibration in force and write the file; the message
        for the reply.

        Each step is measured on the calibration in force, so a second one before a
        restart would build on what is not in force: refused.  Raises ``ValueError`` (a
        bad value, named; or that refusal) or ``OSError`` (the file).
        """
        with self._lock:
            return self._store(step, measured, summary)

    def _store(self, step: Step, measured: Sequence[dict[str, Any] | None], summary: str) -> str:
        if self.written is not None:
            raise ValueError(
                f"a calibration was written at {self.written.calibration.written_utc} and is "
                "not in force yet: restart gripperd first (each step measures on the "
                "calibration in force)"
            )
        base = self.in_force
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
            raise ValueError(_UNSEEN_SOURCE.sub("", str(exc))) from None
        problems = self.check(cal)
        if problems:
            raise ValueError("; ".join(f"{key}: {text}" for key, text in problems))
        kept = ""
        if base is None and self.path.exists():  # not loaded (calibration.load: false)
            old = self.path.with_name(self.path.name + ".old")
            self.path.replace(old)
            kept = f" (the file that was not in force is kept as {old})"
        calfile.write(self.path, cal)
        self.written = cal
        return f"written to {self.path}{kept}; it takes effect when gripperd starts again"
