"""Recordings of per-tick data: stored by the loop in place, written to CSV elsewhere.

``RecordBuffer`` is preallocated once (for the daemon, in the memory it shares with the
control process, ``gripperd.daemon.shared``), so the loop's per-tick ``add`` only stores
floats.  ``write_csv`` turns what was stored into the columns of
``gripperd.protocol.record_format`` (degrees, phi only where it is defined, NaN as an empty
field), in chunks, so the process writing it never holds the interpreter for long.
``check_name`` is the rule for the names operators give.
"""

from __future__ import annotations

import io
import re
import time
from array import array
from collections.abc import Sequence
from typing import BinaryIO, Final

import numpy as np
from numpy.typing import NDArray

from gripperd.control.finger import FingerController
from gripperd.poses import plane_deg, polar_deg
from gripperd.protocol.record_format import RECORD_BYTES_PER_TICK, RECORD_COLUMNS
from hal.types import COILS_PER_FINGER, N_FINGERS

VALUES_PER_TICK: Final = RECORD_BYTES_PER_TICK // 8
_TICK: Final = 3  # deadline [s], lateness [s], state (1 enabled)
_FINGER: Final = 14  # p, ref p, target p (2 each), coil, p rate (2), sliding (2), 3 LVDTs [m]
_CHUNK_ROWS: Final = 600  # ~60 KB of text: each chunk's C calls take well under 100 us
_NAME: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}\.csv")
_FORMATS: Final = (
    ["%.6f", "%.1f", "%d", "%d"] + ["%.5f"] * 12 + ["%d"] + ["%.6g"] * 4 + ["%.6f"] * 3
)
assert _TICK + N_FINGERS * _FINGER == VALUES_PER_TICK
assert len(_FORMATS) == len(RECORD_COLUMNS)

Array = NDArray[np.float64]


def check_name(name: str) -> str:
    """A recording's file name: a plain name ending in ``.csv``, or ``ValueError``."""
    if not _NAME.fullmatch(name) or ".." in name:
        raise ValueError(
            f"record name {name!r} must be a plain file name ending in .csv "
            "(letters, digits, '.', '_', '-'; no directories)"
        )
    return name


def default_name() -> str:
    """``record-<UTC time>.csv``."""
    return time.strftime("record-%Y%m%dT%H%M%SZ.csv", time.gmtime())


class RecordBuffer:
    """Up to ``capacity`` ticks of the three fingers, in ``buf`` (``VALUES_PER_TICK``
    float64 per tick; allocated here when not given)."""

    __slots__ = ("_buf", "capacity", "limit", "ticks")

    def __init__(self, capacity: int, buf: memoryview[float] | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1 tick, got {capacity}")
        need = capacity * VALUES_PER_TICK
        if buf is None:
            self._buf: memoryview[float] | array[float] = array("d", bytes(8 * need))
        elif buf.format != "d" or len(buf) < need:
            raise ValueError(f"buf must hold {need} float64, got {len(buf)}")
        else:
            self._buf = buf
        self.capacity = capacity
        self.limit = capacity  # ticks of the recording under way
        self.ticks = 0

    def start(self, ticks: int) -> None:
        """A new recording of ``ticks`` ticks (at most ``capacity``)."""
        if not 1 <= ticks <= self.capacity:
            raise ValueError(f"a recording of {ticks} ticks does not fit ({self.capacity})")
        self.limit = ticks
        self.ticks = 0

    @property
    def full(self) -> bool:
        return self.ticks >= self.limit

    def add(
        self,
        deadline_s: float,
        lateness_s: float,
        enabled: bool,
        fingers: Sequence[FingerController],
        coils: Sequence[int],
        lvdt_m: Sequence[float],
    ) -> bool:
        """Loop side, once per tick: store this tick; True once the recording is full."""
        buf = self._buf
        i = self.ticks * VALUES_PER_TICK
        buf[i] = deadline_s
        buf[i + 1] = lateness_s
        buf[i + 2] = 1.0 if enabled else 0.0
        i += _TICK
        for f in range(N_FINGERS):
            fc = fingers[f]
            ref = fc.reference
            z = COILS_PER_FINGER * f
            buf[i] = fc.p1
            buf[i + 1] = fc.p2
            buf[i + 2] = ref.p1
            buf[i + 3] = ref.p2
            buf[i + 4] = ref.target_p1
            buf[i + 5] = ref.target_p2
            buf[i + 6] = coils[f]
            buf[i + 7] = fc.v1
            buf[i + 8] = fc.v2
            buf[i + 9] = fc.sx
            buf[i + 10] = fc.sy
            buf[i + 11] = lvdt_m[z]
            buf[i + 12] = lvdt_m[z + 1]
            buf[i + 13] = lvdt_m[z + 2]
            i += _FINGER
        ticks = self.ticks + 1
        self.ticks = ticks
        return ticks >= self.limit

    def values(self, ticks: int | None = None) -> Array:
        """The first ``ticks`` ticks (default: all stored) as an array (ticks, values)."""
        n = self.ticks if ticks is None else min(ticks, self.capacity)
        flat = np.frombuffer(memoryview(self._buf), dtype=np.float64, count=n * VALUES_PER_TICK)
        return flat.reshape(n, VALUES_PER_TICK)


def pose_columns(p: Array) -> tuple[Array, Array, Array, Array]:
    """``(alpha, phi, x, y)`` [deg] of tilt vectors ``p`` (..., 2), as ``gripperd.display``:
    phi NaN below ``PHI_MIN_ALPHA_DEG`` (and wherever p is unknown)."""
    alpha, phi = polar_deg(p)
    x, y = plane_deg(p)
    return alpha, phi, x, y


def write_csv(values: Array, out: BinaryIO, rows_per_chunk: int = _CHUNK_ROWS) -> int:
    """Write ``values`` (``RecordBuffer.values``) as the CSV of ``RECORD_COLUMNS``.

    One row per finger per tick; ``t_s`` from the first tick's deadline.  In chunks,
    letting other threads run between them.  Returns the number of rows.
    """
    write_header(out)
    if not len(values):
        return 0
    return write_rows(values, values[0, 0], out, rows_per_chunk)


def write_header(out: BinaryIO) -> None:
    """The CSV's header line."""
    out.write((",".join(RECORD_COLUMNS) + "\n").encode())


def write_rows(values: Array, t0_s: float, out: BinaryIO, rows_per_chunk: int = _CHUNK_ROWS) -> int:
    """Append the rows of ``values`` (some ticks of a recording) with ``t_s`` from
    ``t0_s``, the recording's first deadline; returns the number of rows."""
    ticks = len(values)
    t0 = t0_s
    per_chunk = max(1, rows_per_chunk // N_FINGERS)
    for start in range(0, ticks, per_chunk):
        block = values[start : start + per_chunk]
        n = len(block)
        head = np.repeat(block[:, :_TICK], N_FINGERS, axis=0)
        fingers = block[:, _TICK:].reshape(n * N_FINGERS, _FINGER)
        pose = np.column_stack(pose_columns(fingers[:, 0:2]))
        ref = np.column_stack(pose_columns(fingers[:, 2:4]))
        target = np.column_stack(pose_columns(fingers[:, 4:6]))
        table = np.column_stack(
            [
                head[:, 0] - t0,
                head[:, 1] * 1e6,
                np.tile(np.arange(N_FINGERS), n),
                head[:, 2],
                pose,
                ref,
                target,
                fingers[:, 6],
                fingers[:, 7:11],
                fingers[:, 11:14] * 1e3,
            ]
        )
        text = io.StringIO()
        np.savetxt(text, table, fmt=_FORMATS, delimiter=",")
        out.write(text.getvalue().replace("nan", "").encode())
        time.sleep(0)  # let another thread have the interpreter between chunks
    return ticks * N_FINGERS
