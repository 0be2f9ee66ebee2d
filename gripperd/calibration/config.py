"""Configuration of commissioning (``calibration:``): where the calibration file lives and
the bounds of the wiring check's pulses, which the daemon enforces."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hal.keys import param

#: The calibration file's name, in the parent of ``record.directory`` unless ``file`` says.
FILE_NAME = "calibration.yaml"


@dataclass(frozen=True, slots=True)
class CalibrationConfig:
    """The calibration file (docs/commissioning.md) and the limits of ``pulse``."""

    file: str | None = param(
        None,
        doc="The calibration file gripperctl calibrate writes and gripperd run loads at start "
        "(null: calibration.yaml beside record.directory, e.g. /var/lib/gripperd)",
    )
    load: bool = param(
        True, doc="Load the calibration file at start (false: run on the configuration alone)"
    )
    max_pulse_level: float = param(
        0.5,
        doc="Highest force level of a wiring pulse (the pulse command), as a fraction of "
        "the coil's rated force",
        gt=0,
        le=1,
    )
    max_pulse_s: float = param(
        0.05, doc="Longest wiring pulse (the pulse command)", unit="s", gt=0, le=0.2
    )

    def path(self, record_directory: str) -> Path:
        """The calibration file: ``file``, or ``calibration.yaml`` beside the recordings."""
        if self.file is not None:
            return Path(self.file)
        return Path(record_directory).parent / FILE_NAME

    def validate(self) -> list[tuple[str, str]]:
        if self.file is not None and (not self.file or self.file.endswith("/")):
            return [("file", f"must name a file, got {self.file!r}")]
        return []
