"""A recording read for commissioning: per finger the coils written, the LVDTs read, the
measured tilt, and whether the coils could fire.

The columns are those of ``gripperd.protocol.record_format`` (``gripperctl record``,
``gripperd run --trace``, ``gripperd simulate --record``); only those of
``USED_COLUMNS`` are read.  Every problem is a ``RecordingError`` that names the file
(docs/identify.md, *When it fails*).  ``gripperd identify`` and ``gripperctl calibrate``
both read recordings here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from gripperd.errors import EXIT_USAGE, GripperdError
from hal.types import COILS_PER_FINGER, N_FINGERS

Array = NDArray[np.float64]

USED_COLUMNS: Final = (
    "t_s",
    "finger",
    "coil",
    "lvdt1_mm",
    "lvdt2_mm",
    "lvdt3_mm",
    "state",
    "x_deg",
    "y_deg",
)
"""The columns commissioning reads; a recording may have more."""

#: Largest relative difference between the recording's tick and the configured period.
PERIOD_TOLERANCE: Final = 0.02


class RecordingError(GripperdError):
    """The file is not a recording identification can use (exit status 2)."""

    exit_code: int = EXIT_USAGE


@dataclass(frozen=True)
class FingerRecord:
    """One finger's rows, tick by tick: ``coil[k]`` written in tick ``k`` (0: none),
    ``lvdt_m[k]`` the three LVDTs [m] read in it (each bellow's, calibrated),
    ``xy_deg[k]`` the measured tilt in the plane, ``enabled[k]`` 1 while coils may fire."""

    finger: int
    coil: NDArray[np.int64]
    lvdt_m: Array  # (ticks, 3)
    xy_deg: Array  # (ticks, 2)
    enabled: Array  # (ticks,)

    @property
    def ticks(self) -> int:
        return len(self.coil)

    def switch_ons(self) -> NDArray[np.int64]:
        """The ticks at which a coil is switched on (another than the tick before's)."""
        before = np.concatenate([[0], self.coil[:-1]])
        return np.flatnonzero((self.coil != before) & (self.coil != 0))

    def pulses(self) -> tuple[int, int, int]:
        """How many times each coil (1..3) was switched on."""
        started = self.coil[self.switch_ons()]
        return (
            int(np.sum(started == 1)),
            int(np.sum(started == 2)),
            int(np.sum(started == 3)),
        )


@dataclass(frozen=True)
class Recording:
    """The fingers of a recording, and its tick [s] as recorded."""

    path: Path
    period_s: float
    fingers: dict[int, FingerRecord]
    late_ticks: int = 0  # ticks more than half a period late (skipped deadlines)

    @property
    def duration_s(self) -> float:
        ticks = max((r.ticks for r in self.fingers.values()), default=0)
        return ticks * self.period_s


def load_recording(path: Path, period_s: float, *, in_ticks: bool = False) -> Recording:
    """Read ``path`` and check it against the configured control period ``period_s``.

    ``in_ticks``: every row is one tick of ``period_s`` whatever the recorded times say
    (the simulated gripper and the node advance one period per tick, also when a loaded
    machine skips deadlines); the rate is not checked.
    """
    try:
        with path.open(encoding="utf-8") as fh:
            header = fh.readline().strip()
            body = fh.read()
    except OSError as exc:
        raise RecordingError(f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise RecordingError(f"{path}: not a CSV file (not text)") from None
    names = [n.strip() for n in header.split(",")] if header else []
    missing = [c for c in USED_COLUMNS if c not in names]
    if missing:
        raise RecordingError(
            f"{path} is not a gripperd recording with LVDT readings: no column(s) "
            f"{', '.join(missing)} (the header is {header[:80]!r}); record with "
            "`gripperctl record` or `gripperd simulate --record`"
        )
    lines = [line for line in body.splitlines() if line.strip()]
    if not lines:
        raise RecordingError(f"{path} has no rows")
    index = [names.index(c) for c in USED_COLUMNS]
    table = np.empty((len(lines), len(USED_COLUMNS)))
    for row, line in enumerate(lines):
        fields = line.split(",")
        if len(fields) != len(names):
            raise RecordingError(f"{path}:{row + 2}: {len(fields)} fields for {len(names)} columns")
        try:
            table[row] = [float(fields[i]) for i in index]
        except ValueError:
            bad = next(
                c for c, i in zip(USED_COLUMNS, index, strict=True) if not _number(fields[i])
            )
            raise RecordingError(
                f"{path}:{row + 2}: {bad} is {fields[names.index(bad)].strip()!r}, not a number"
            ) from None
    if not np.all(np.isfinite(table)):
        row = int(np.flatnonzero(~np.all(np.isfinite(table), axis=1))[0])
        raise RecordingError(
            f"{path}:{row + 2}: an empty or non-finite value in one of {', '.join(USED_COLUMNS)}"
        )
    return _split(path, table, period_s, in_ticks)


def _number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _split(path: Path, table: Array, period_s: float, in_ticks: bool) -> Recording:
    finger_col = table[:, 1]
    coil_col = table[:, 2]
    if np.any(finger_col != np.round(finger_col)) or np.any(
        (finger_col < 0) | (finger_col >= N_FINGERS)
    ):
        raise RecordingError(f"{path}: finger must be 0..{N_FINGERS - 1}")
    if np.any(coil_col != np.round(coil_col)) or np.any(
        (coil_col < 0) | (coil_col > COILS_PER_FINGER)
    ):
        raise RecordingError(f"{path}: coil must be 0..{COILS_PER_FINGER} (0: none)")
    fingers: dict[int, FingerRecord] = {}
    ticks: list[Array] = []
    for f in sorted({int(x) for x in finger_col}):
        rows = table[finger_col == f]
        fingers[f] = FingerRecord(
            f, rows[:, 2].astype(np.int64), rows[:, 3:6] * 1e-3, rows[:, 7:9], rows[:, 6]
        )
        ticks.append(rows[:, 0])
    lengths = {len(t) for t in ticks}
    if len(lengths) != 1:
        raise RecordingError(f"{path}: the fingers have different numbers of rows")
    t = ticks[0]
    if len(t) < 2:
        raise RecordingError(f"{path}: a single tick is not a recording of a motion")
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        raise RecordingError(f"{path}: t_s must increase from one tick to the next")
    recorded = period_s if in_ticks else float(np.median(dt))
    if not math.isclose(recorded, period_s, rel_tol=PERIOD_TOLERANCE):
        raise RecordingError(
            f"{path}: recorded at {1.0 / recorded:.6g} Hz, but the configuration runs at "
            f"{1.0 / period_s:.6g} Hz (control.rate_hz): identify with the configuration "
            "the recording was made with"
        )
    late = int(np.sum(dt > 1.5 * recorded))
    return Recording(path, recorded, fingers, late)
