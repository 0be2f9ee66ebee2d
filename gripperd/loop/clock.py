"""Clocks for the fixed-rate loop: the real monotonic clock and a virtual one for batch runs.

All times are seconds on one monotonic time line.  A clock can ``sleep_until`` an absolute
time and ``spin_until`` one (busy-wait); the loop's ``"sleep_spin"`` strategy uses both.
``spin_until`` is part of the protocol because a virtual clock cannot be busy-waited on
(its time only moves when asked to), so the clock, not the loop, owns the busy-wait.
"""

from __future__ import annotations

import time
from typing import Protocol

from mypy_extensions import mypyc_attr


class Clock(Protocol):
    """A monotonic time source [s] that can wait for absolute times on its own time line."""

    def now(self) -> float:
        """The current time [s]; never decreases."""
        ...

    def sleep_until(self, t: float) -> None:
        """Block, yielding the CPU, until ``now() >= t`` (at once if ``t`` has passed)."""
        ...

    def spin_until(self, t: float) -> None:
        """Busy-wait, without yielding the CPU, until ``now() >= t``."""
        ...


class MonotonicClock:
    """The real clock: ``time.monotonic`` (``clock_gettime(CLOCK_MONOTONIC)`` on Linux).

    Python 3.11 does not expose ``clock_nanosleep``, so ``sleep_until`` calls
    ``time.sleep(t - now())``.  On Linux CPython 3.11+ turns that relative time back into an
    absolute ``CLOCK_MONOTONIC`` deadline and sleeps with
    ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)``, restarting after signals, so the
    only window for error is the sub-microsecond gap between our ``now()`` and its own.  A
    ctypes call to libc's ``clock_nanosleep`` would close that gap but adds a foreign call
    per tick and a libc dependency for no measurable gain.  The sleep overshoots by the
    thread's timer slack (50 us by default for SCHED_OTHER threads) plus the wake-up latency
    of the scheduler; ``"sleep_spin"`` absorbs both.

    ``time.perf_counter`` is the same clock on Linux; ``monotonic`` is used because it is
    documented as the clock of ``time.sleep``'s deadline.
    """

    __slots__ = ()

    def now(self) -> float:
        """``time.monotonic()`` [s]."""
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        """Sleep until ``t`` [s] on ``time.monotonic``'s time line; return at once if past."""
        remaining = t - time.monotonic()
        if remaining > 0.0:
            time.sleep(remaining)

    def spin_until(self, t: float) -> None:
        """Busy-wait on ``time.monotonic`` until it reaches ``t`` [s]."""
        now = time.monotonic
        while now() < t:
            pass


@mypyc_attr(allow_interpreted_subclasses=True)  # a test clock derives from it
class SimulatedClock:
    """Virtual time [s]: sleeping or spinning jumps straight to the deadline.

    A batch simulation on this clock runs as fast as the machine allows and is
    deterministic: the loop's lateness is exactly zero unless a tick charges compute time
    with ``advance``, in which case time moves by exactly what was charged.
    """

    __slots__ = ("_t",)

    def __init__(self, start_s: float = 0.0) -> None:
        """``start_s``: the initial virtual time [s]."""
        self._t = start_s

    def now(self) -> float:
        """The virtual time [s]."""
        return self._t

    def sleep_until(self, t: float) -> None:
        """Jump to ``t`` [s] if it is in the future."""
        self._t = max(self._t, t)

    def spin_until(self, t: float) -> None:
        """Jump to ``t`` [s] if it is in the future (same as ``sleep_until``)."""
        self._t = max(self._t, t)

    def advance(self, dt: float) -> None:
        """Charge ``dt`` >= 0 [s] of simulated work: move the time forward by ``dt``."""
        if dt < 0.0:
            raise ValueError(f"cannot advance a monotonic clock by {dt} s")
        self._t += dt
