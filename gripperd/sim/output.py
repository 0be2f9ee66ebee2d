"""Writing a simulation's results: ``trace.csv``, ``summary.json`` and ``plot.png``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gripperd.fileio import atomic_write
from gripperd.sim.batch import SimResult
from gripperd.sim.metrics import polar_deg, tip_angle_deg

TRACE_COLUMNS = (
    "t_s",
    "finger",
    "alpha_deg",
    "phi_deg",
    "alpha_ref_deg",
    "phi_ref_deg",
    "coil",
    "alpha_target_deg",
    "phi_target_deg",
    "alpha_meas_deg",
    "phi_meas_deg",
    "error_deg",
)


def trace_table(result: SimResult) -> np.ndarray:
    """Rows (tick-major, then finger) with the columns of ``TRACE_COLUMNS``."""
    n, nf = result.coil.shape
    a, f = polar_deg(result.tilt)
    ar, fr = polar_deg(result.tilt_ref)
    at, ft = polar_deg(result.tilt_target)
    am, fm = polar_deg(result.tilt_meas)
    err = tip_angle_deg(result.tilt, result.tilt_target)
    cols = [
        np.repeat(result.t_s, nf),
        np.tile(np.arange(nf), n),
        a.ravel(),
        f.ravel(),
        ar.ravel(),
        fr.ravel(),
        result.coil.ravel().astype(float),
        at.ravel(),
        ft.ravel(),
        am.ravel(),
        fm.ravel(),
        err.ravel(),
    ]
    return np.column_stack(cols)


def write_trace(result: SimResult, path: Path) -> None:
    table = trace_table(result)
    fmt = ["%.6f", "%d", *(["%.5f"] * 4), "%d", *(["%.5f"] * 5)]
    import io  # noqa: PLC0415 - only needed here

    buf = io.StringIO()
    np.savetxt(buf, table, fmt=fmt, delimiter=",", header=",".join(TRACE_COLUMNS), comments="")
    atomic_write(path, buf.getvalue().encode())


def write_summary(summary: dict[str, object], path: Path) -> None:
    atomic_write(path, (json.dumps(summary, indent=2, sort_keys=True) + "\n").encode())
