"""A recording (``record``'s CSV, docs/control-protocol.md) as arrays per finger: what the
commissioning analyses read."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from gripperd.errors import GripperdError
from gripperd.protocol.record_format import RECORD_COLUMNS
from hal.types import N_FINGERS

Array = NDArray[np.float64]
_NEEDED = (
    "t_s",
    "finger",
    "state",
    "coil",
    "lvdt1_mm",
    "lvdt2_mm",
    "lvdt3_mm",
    "x_deg",
    "y_deg",
)


class RecordingError(GripperdError):
    """A recording that cannot be read, or is not the protocol's."""


@dataclass(frozen=True)
class Recording:
    """Per tick: ``t_s`` (n,), and per finger ``coil`` (3, n), ``lvdt_m`` (3, n, 3)
    (each bellow's calibrated LVDT), ``xy_deg`` (3, n, 2) (the measured tilt in the
    plane), ``enabled`` (n,) (1 while the coils may fire)."""

    t_s: Array
    coil: NDArray[np.int64]
    lvdt_m: Array
    xy_deg: Array
    enabled: Array

    @property
    def period_s(self) -> float:
        return float(np.median(np.diff(self.t_s))) if len(self.t_s) > 1 else math.nan


def read_recording(path: Path) -> Recording:
    """The recording at ``path``, or ``RecordingError`` saying what is wrong with it."""
    try:
        with path.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            rows = list(reader)
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"cannot read the recording {path}: {exc}") from None
    if header is None or any(c not in header for c in _NEEDED):
        raise RecordingError(
            f"{path} is not a recording of gripperd (columns {', '.join(RECORD_COLUMNS)})"
        )
    index = [header.index(c) for c in _NEEDED]
    try:
        table = np.array(
            [[float(r[i]) if r[i] != "" else math.nan for i in index] for r in rows], dtype=float
        )
    except (ValueError, IndexError):
        raise RecordingError(f"{path}: a row is not numbers of the recording's columns") from None
    if len(table) < N_FINGERS or len(table) % N_FINGERS:
        raise RecordingError(f"{path}: {len(table)} rows are not whole ticks of three fingers")
    ticks = table.reshape(-1, N_FINGERS, len(_NEEDED))
    if not np.array_equal(ticks[:, :, 1], np.tile(np.arange(N_FINGERS), (len(ticks), 1))):
        raise RecordingError(f"{path}: the rows are not fingers 0, 1, 2 tick after tick")
    return Recording(
        t_s=ticks[:, 0, 0],
        coil=ticks[:, :, 3].T.astype(np.int64),
        lvdt_m=np.transpose(ticks[:, :, 4:7], (1, 0, 2)) * 1e-3,
        xy_deg=np.transpose(ticks[:, :, 7:9], (1, 0, 2)),
        enabled=ticks[:, 0, 2],
    )
