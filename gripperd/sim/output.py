"""Writing a simulation's results: ``trace.csv``, ``summary.json`` and ``plot.png``."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import numpy as np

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


@contextlib.contextmanager
def atomic_open(path: Path, *, mode: int | None = None, gid: int = -1) -> Iterator[BinaryIO]:
    """A binary file that appears at ``path`` whole, or not at all.

    The data goes to a temporary file in the same directory; on a clean exit it is
    fsynced, renamed over ``path`` and the directory fsynced, so a reader never sees half
    a file and a crash right after loses nothing.  On an exception the temporary file is
    removed.  ``mode`` and ``gid`` (-1: unchanged) are set before the rename, so the file
    never appears with other permissions.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as fh:
            if gid != -1:
                os.fchown(fh.fileno(), -1, gid)
            if mode is not None:
                os.fchmod(fh.fileno(), mode)
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def atomic_write(path: Path, data: bytes, *, mode: int | None = None, gid: int = -1) -> None:
    """Write ``path`` whole or not at all (``atomic_open``)."""
    with atomic_open(path, mode=mode, gid=gid) as fh:
        fh.write(data)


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
