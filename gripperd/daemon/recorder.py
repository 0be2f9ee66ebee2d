"""Recordings of per-tick data: filled by the loop in place, written to CSV by a thread.

A ``Recording`` is allocated whole before the loop sees it (by the control socket's
server thread), so the loop's per-tick ``add`` only stores floats into a preallocated
``array('d')``.  When it is full the loop hands it to the ``RecordWriter`` thread, which
converts the tilt vectors to degrees and writes the CSV atomically (temporary file, fsync,
rename): the loop never does file I/O, and a reader never sees half a file.
"""

from __future__ import annotations

import array
import io
import math
import queue
import re
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO, Final

import numpy as np
import structlog

from gripperd.control.finger import FingerController
from gripperd.daemon.record_format import RECORD_COLUMNS
from gripperd.fileio import atomic_open
from gripperd.sim.metrics import polar_deg
from hal.base import N_FINGERS

_FIELDS: Final = 9  # t, p1, p2, ref p1, ref p2, coil, target p1, target p2, enabled
_CHUNK_ROWS: Final = 600  # ~40 KB of text: each chunk's C calls take well under 100 us
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}\.csv$")


def check_name(name: str) -> str:
    """A recording's file name: a plain name ending in ``.csv``, or ``ValueError``."""
    if not _NAME.match(name) or ".." in name:
        raise ValueError(
            f"record name {name!r} must be a plain file name ending in .csv "
            "(letters, digits, '.', '_', '-'; no directories)"
        )
    return name


def default_name() -> str:
    """``record-<UTC time>.csv``."""
    return time.strftime("record-%Y%m%dT%H%M%SZ.csv", time.gmtime())


class Recording:
    """``seconds`` of per-tick data of the three fingers, to be written to ``path``."""

    __slots__ = ("_buf", "_i", "_period_s", "error", "n_ticks", "path", "rows", "seconds", "ticks")

    def __init__(self, path: Path, seconds: float, period_s: float) -> None:
        self.path = path
        self.seconds = seconds
        self._period_s = period_s
        self.n_ticks = max(1, math.ceil(seconds / period_s))
        self._buf = array.array("d", bytes(8 * self.n_ticks * N_FINGERS * _FIELDS))
        self._i = 0
        self.ticks = 0
        self.rows = 0  # set once written
        self.error: str | None = None

    @property
    def full(self) -> bool:
        return self.ticks >= self.n_ticks

    @property
    def elapsed_s(self) -> float:
        return self.ticks * self._period_s

    def add(self, fingers: Sequence[FingerController], coils: Sequence[int], enabled: bool) -> bool:
        """Loop side, once per tick: store this tick; True once the recording is full."""
        buf = self._buf
        i = self._i
        t = self.ticks * self._period_s
        state = 1.0 if enabled else 0.0
        for f in range(N_FINGERS):
            fc = fingers[f]
            ref = fc.reference
            buf[i] = t
            buf[i + 1] = fc.p1
            buf[i + 2] = fc.p2
            buf[i + 3] = ref.p1
            buf[i + 4] = ref.p2
            buf[i + 5] = coils[f]
            buf[i + 6] = ref.target_p1
            buf[i + 7] = ref.target_p2
            buf[i + 8] = state
            i += _FIELDS
        self._i = i
        self.ticks += 1
        return self.ticks >= self.n_ticks

    def write_csv(self, out: BinaryIO, rows_per_chunk: int = _CHUNK_ROWS) -> int:
        """Write the recorded ticks as CSV (degrees), one row per finger per tick.

        In chunks of ``rows_per_chunk`` rows, letting other threads run between them:
        this runs in the writer thread of the daemon, and every long C call (a big
        conversion, encode or write) would hold the GIL the loop thread needs.  Returns
        the number of rows.
        """
        a = np.frombuffer(self._buf, dtype=np.float64)[: self._i].reshape(-1, _FIELDS)
        out.write((",".join(RECORD_COLUMNS) + "\n").encode())
        fmt = ["%.6f", "%d", "%.5f", "%.5f", "%.5f", "%.5f", "%d", "%.5f", "%.5f", "%d"]
        finger_of_row = np.arange(len(a)) % N_FINGERS
        for start in range(0, len(a), rows_per_chunk):
            c = a[start : start + rows_per_chunk]
            am, fm = polar_deg(c[:, 1:3])
            ar, fr = polar_deg(c[:, 3:5])
            at, ft = polar_deg(c[:, 6:8])
            finger = finger_of_row[start : start + len(c)]
            table = np.column_stack([c[:, 0], finger, am, fm, ar, fr, c[:, 5], at, ft, c[:, 8]])
            buf = io.StringIO()
            np.savetxt(buf, table, fmt=fmt, delimiter=",")
            out.write(buf.getvalue().encode())
            time.sleep(0)  # hand the GIL over if the loop is waiting for it
        return len(a)

    def csv_bytes(self) -> bytes:
        """The whole CSV in memory (for tests and tools; the daemon streams it)."""
        out = io.BytesIO()
        self.write_csv(out)
        return out.getvalue()


class RecordWriter:
    """One thread that writes finished recordings; ``last`` is the latest one handed over."""

    def __init__(self, file_mode: int, gid: int = -1) -> None:
        self._mode = file_mode
        self._gid = gid
        self._queue: queue.SimpleQueue[Recording | None] = queue.SimpleQueue()
        self._log = structlog.get_logger("gripperd.record")
        self._thread = threading.Thread(target=self._run, name="gripperd-record", daemon=True)
        self._started = False
        #: The latest recording handed over, and whether its file is written.
        self.last: Recording | None = None
        self.last_written = threading.Event()

    def start(self) -> None:
        self._thread.start()
        self._started = True

    def submit(self, recording: Recording) -> None:
        """Loop side: hand a full (or cut short) recording over; no I/O here."""
        self.last_written.clear()
        self.last = recording
        self._queue.put(recording)

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what was handed over, then stop the thread."""
        if self._started:
            self._queue.put(None)
            self._thread.join(timeout_s)
            self._started = False

    def _run(self) -> None:
        while True:
            recording = self._queue.get()
            if recording is None:
                return
            self._write(recording)

    def _write(self, recording: Recording) -> None:
        try:
            with atomic_open(recording.path, mode=self._mode, gid=self._gid) as out:
                recording.write_csv(out)
        except Exception as exc:  # a full disk must not take the daemon down
            recording.error = f"{type(exc).__name__}: {exc}"
            self._log.error("record_failed", path=str(recording.path), error=recording.error)
        else:
            recording.rows = recording.ticks * N_FINGERS
            self._log.info(
                "recorded", path=str(recording.path), rows=recording.rows, seconds=recording.seconds
            )
        if recording is self.last:
            self.last_written.set()
