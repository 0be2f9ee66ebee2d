"""The memory the control loop shares with the control process (docs/daemon.md).

One anonymous ``MAP_SHARED`` mapping made before the fork: counters, the status snapshot
under a semaphore the loop only tries, the loop's statistics windows and the recording
buffer.  docs/daemon.md, *What they share*.
"""

from __future__ import annotations

import itertools
import mmap
import multiprocessing
from typing import Final

from gripperd.protocol.record_format import RECORD_BYTES_PER_TICK
from hal.types import N_FINGERS

# -- ints ---------------------------------------------------------------------------------
ESTOP_REQUESTS: Final = 0  # control process: one more per e-stop request
ESTOP_ACKS: Final = 1  # loop: the ESTOP_REQUESTS value it has latched
REQUEST_HINT: Final = 2  # control process: one more per request written to the pipe
RECORD_TICKS: Final = 3  # loop: ticks stored in the recording under way
RECORD_ACTIVE: Final = 4  # loop: 1 while a recording is being filled
TEXT_LENGTH: Final = 5  # loop (under the lock): bytes of the fault text
TAKEN_ID: Final = 6  # loop (under the lock): the last command it took to apply
CANCELLED_ID: Final = 7  # either (under the lock): commands up to this id are never applied
CONTROL_BEAT: Final = 8  # control process: one more every CONTROL_BEAT_S (it is alive)
RECORD_ID: Final = 9  # loop: the request id of the recording in the buffer
_INTS: Final = 16

CONTROL_BEAT_S: Final = 0.1
"""How often the control process bumps ``CONTROL_BEAT``."""

# -- status (float64, under the lock) -----------------------------------------------------
PUBLISHED_S: Final = 0  # monotonic time of the publication (the tick's deadline)
STARTED_S: Final = 1  # monotonic time the daemon left ``starting``
STATE: Final = 2  # index in ``service.STATES``
FAULT: Final = 3  # index in ``supervisor.Fault`` order, -1: none
RESET_BLOCKED: Final = 4  # 1: a reset would be refused now
TICKS: Final = 5
OVERRUNS: Final = 6
SKIPPED: Final = 7
LATENESS_MAX_S: Final = 8
COMPUTE_MAX_S: Final = 9
CAUSES: Final = 10  # bit mask, ``supervisor.CAUSE_NAMES`` order
FINGERS: Final = 16
FINGER_VALUES: Final = 8  # p1, p2, ref p1, ref p2, target p1, target p2, coil, settled
_STATUS: Final = FINGERS + FINGER_VALUES * N_FINGERS

TEXT_BYTES: Final = 1024

LOCK_WAIT_S: Final = 0.05
"""Longest wait of the control process for the status lock before it reads anyway."""


class SharedRegion:
    """The shared mapping and its typed views; see the module's docstring.

    ``stats_window``: the loop's statistics window [ticks]; ``record_ticks``: the longest
    recording [ticks] (0: recordings off).
    """

    def __init__(self, stats_window: int, record_ticks: int) -> None:
        if stats_window < 1 or record_ticks < 0:
            raise ValueError(f"bad sizes: window {stats_window}, recording {record_ticks}")
        sizes = (
            8 * _INTS,
            8 * _STATUS,
            TEXT_BYTES,
            8 * (stats_window + 2),  # lateness: count, max, window
            8 * (stats_window + 2),  # compute
            RECORD_BYTES_PER_TICK * record_ticks,
        )
        self._mm = mmap.mmap(-1, sum(sizes))  # anonymous: MAP_SHARED | MAP_ANONYMOUS
        view = memoryview(self._mm)
        offsets = [0]
        for size in sizes:
            offsets.append(offsets[-1] + size)
        part = [view[a:b] for a, b in itertools.pairwise(offsets)]
        self.ints = part[0].cast("q")
        self.status = part[1].cast("d")
        self.text = part[2]
        #: ``LatencyStats(window, shared=...)`` buffers: count, max, then the window.
        self.lateness = part[3].cast("d")
        self.compute = part[4].cast("d")
        self.record = part[5].cast("d") if record_ticks else memoryview(bytearray(8)).cast("d")
        self.record_ticks = record_ticks
        self.stats_window = stats_window
        self.lock = multiprocessing.get_context("fork").Lock()
        self.status[FAULT] = -1.0

    @property
    def nbytes(self) -> int:
        """The size of the mapping [bytes]."""
        return len(self._mm)

    def set_text(self, text: str) -> None:
        """The fault text, while holding ``lock`` (the loop, on a change only)."""
        data = text.encode("utf-8", "replace")[:TEXT_BYTES]
        self.text[: len(data)] = data
        self.ints[TEXT_LENGTH] = len(data)

    def snapshot(self, *, locked: bool = True) -> tuple[list[float], str]:
        """A copy of the status and the fault text (the control process).

        ``locked``: the caller holds ``lock`` (a consistent copy); False: read anyway (a
        loop that died holding it).  ``ControlRouter`` tries the lock without blocking.
        """
        if not locked:
            return self._copy()
        if not self.lock.acquire(timeout=LOCK_WAIT_S):
            return self._copy()
        try:
            return self._copy()
        finally:
            self.lock.release()

    def _copy(self) -> tuple[list[float], str]:
        values = [float(v) for v in self.status]
        n = min(max(0, int(self.ints[TEXT_LENGTH])), TEXT_BYTES)
        return values, bytes(self.text[:n]).decode("utf-8", "replace")
