"""Writing a simulation's results: ``trace.csv``, ``summary.json`` and ``plot.png``.

The trace is one row per finger per tick (docs/scenario-format.md, *Output*).  Poses are
given as alpha/phi and in the tilt plane x/y [deg]; phi is empty (not a number) below
``gripperd.display.PHI_MIN_ALPHA_DEG``, where it is noise (the recording's rule).
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path
from typing import Final

import numpy as np
from numpy.typing import NDArray

from gripperd.batch.metrics import tip_angle_deg
from gripperd.batch.simulation import SimResult
from gripperd.fileio import atomic_write
from gripperd.poses import plane_deg, polar_deg

POSES: Final = ("", "_ref", "_target", "_meas")
"""The poses of the trace, by column suffix: the plant's true pose, the reference, the
target, the pose the controller measured."""

TRACE_COLUMNS: Final = (
    "t_s",
    "finger",
    *(f"{q}{pose}_deg" for pose in POSES for q in ("alpha", "phi", "x", "y")),
    "coil",
    "error_deg",
)
"""``t_s``, ``finger``; alpha/phi/x/y of the true pose, the reference, the target and the
measured pose (``alpha_deg`` ... ``y_meas_deg``); the coil fired; the tip-direction
error to the target [deg]."""

_NAN_FIELD = re.compile(rb"(?<=,)-?nan(?=,|\n)")


def trace_table(result: SimResult) -> NDArray[np.float64]:
    """Rows (tick-major, then finger) with the columns of ``TRACE_COLUMNS``."""
    n, nf = result.coil.shape
    cols = [np.repeat(result.t_s, nf), np.tile(np.arange(nf), n).astype(float)]
    for tilt in (result.tilt, result.tilt_ref, result.tilt_target, result.tilt_meas):
        alpha, phi = polar_deg(tilt)
        x, y = plane_deg(tilt)
        cols += [alpha.ravel(), phi.ravel(), x.ravel(), y.ravel()]
    cols.append(result.coil.ravel().astype(float))
    cols.append(tip_angle_deg(result.tilt, result.tilt_target).ravel())
    return np.column_stack(cols)


def trace_columns(result: SimResult) -> dict[str, NDArray[np.float64]]:
    """The trace as columns by name (what ``plot_trace`` takes)."""
    table = trace_table(result)
    return {name: table[:, i] for i, name in enumerate(TRACE_COLUMNS)}


def trace_csv(result: SimResult) -> bytes:
    """``trace.csv``: a header line, then the rows; a NaN (phi near the centre) is empty."""
    fmt = ["%.6f", "%d", *(["%.5f"] * 16), "%d", "%.5f"]
    buf = io.StringIO()
    np.savetxt(
        buf,
        trace_table(result),
        fmt=fmt,
        delimiter=",",
        header=",".join(TRACE_COLUMNS),
        comments="",
    )
    return _NAN_FIELD.sub(b"", buf.getvalue().encode())


def write_trace(result: SimResult, path: Path) -> None:
    atomic_write(path, trace_csv(result))


def write_summary(summary: dict[str, object], path: Path) -> None:
    atomic_write(path, (json.dumps(summary, indent=2, sort_keys=True) + "\n").encode())
