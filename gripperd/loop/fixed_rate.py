"""The fixed-rate loop: one read -> control -> write tick per absolute deadline.

Deadlines are computed, never accumulated, so the schedule cannot drift; after an overrun
the loop skips the deadlines that have passed rather than bursting ticks.  The policy:
docs/design.md, *Time within a tick*; lateness and overruns measured: docs/benchmarks.md.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final

from gripperd.loop.clock import Clock, MonotonicClock
from gripperd.loop.config import LoopConfig, SleepStrategy
from gripperd.loop.stats import LatencyStats

Tick = Callable[[int, float], bool]
"""``tick(k, deadline_s) -> keep_running``: one read -> control -> write cycle.

After skipped deadlines ``k`` jumps by one more than their number."""

_STRATEGIES: Final = ("sleep", "sleep_spin")
_DEFAULTS: Final = LoopConfig()


class FixedRateLoop:
    """Run ``tick`` once per period against absolute deadlines, recording latency stats.

    Per tick the loop records into ``lateness`` the tick's start minus its deadline [s] and
    into ``compute`` the tick's duration [s].  The loop's own per-tick code allocates no
    container and does no logging or I/O: everything is bound to locals before the
    ``while`` (CPython still boxes the floats and ints it computes; they are freed at once).
    """

    def __init__(
        self,
        period_s: float,
        tick: Tick,
        clock: Clock | None = None,
        *,
        strategy: SleepStrategy = _DEFAULTS.sleep,
        spin_s: float = _DEFAULTS.spin_s,
        stats_window: int = _DEFAULTS.stats_window,
        shared_stats: tuple[memoryview[float], memoryview[float]] | None = None,
    ) -> None:
        """A loop of ``period_s`` [s] calling ``tick`` on ``clock`` (default: the real one).

        ``strategy`` and ``spin_s`` [s] choose how deadlines are waited for (see
        ``LoopConfig``); ``stats_window`` is the number of ticks kept for percentiles;
        ``shared_stats`` the lateness and compute buffers to keep them in (``LatencyStats``'s
        ``shared``), for another process to read.
        """
        if not (period_s > 0.0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be finite and > 0, got {period_s}")
        if strategy not in _STRATEGIES:
            raise ValueError(f"strategy must be one of {_STRATEGIES}, got {strategy!r}")
        if not spin_s >= 0.0:
            raise ValueError(f"spin_s must be >= 0, got {spin_s}")
        self.period_s: Final = period_s
        self.strategy: Final = strategy
        self.spin_s: Final = spin_s
        self._tick = tick
        self._clock: Clock = MonotonicClock() if clock is None else clock
        lateness, compute = (None, None) if shared_stats is None else shared_stats
        self.lateness: Final = LatencyStats(stats_window, lateness)
        self.compute: Final = LatencyStats(stats_window, compute)
        self._ticks = 0
        self._overruns = 0
        self._skipped = 0
        self._stop = False
        #: How late the tick being run started [s], from the first deadline it missed:
        #: after a 2 s freeze this is 2 s, although the slot run is the latest one.
        self.lateness_s = 0.0

    @classmethod
    def from_config(
        cls,
        period_s: float,
        tick: Tick,
        config: LoopConfig,
        clock: Clock | None = None,
        shared_stats: tuple[memoryview[float], memoryview[float]] | None = None,
    ) -> FixedRateLoop:
        """A loop of ``period_s`` [s] with the strategy, spin and window of ``config``."""
        return cls(
            period_s,
            tick,
            clock,
            strategy=config.sleep,
            spin_s=config.spin_s,
            stats_window=config.stats_window,
            shared_stats=shared_stats,
        )

    @property
    def ticks(self) -> int:
        """The number of ticks run, over every ``run`` call."""
        return self._ticks

    @property
    def overruns(self) -> int:
        """The number of times the loop reached a deadline only after the next had passed."""
        return self._overruns

    @property
    def skipped(self) -> int:
        """The number of deadlines that got no tick, summed over every overrun."""
        return self._skipped

    @property
    def rate_hz(self) -> float:
        """The nominal tick rate [Hz]."""
        return 1.0 / self.period_s

    @property
    def stop_requested(self) -> bool:
        """Whether ``request_stop`` was called; a stopped loop's ``run`` returns at once."""
        return self._stop

    def request_stop(self) -> None:
        """Ask the loop to stop before its next tick.

        Safe from any thread and from a signal handler: it only sets a flag, which the loop
        reads once per tick (so the stop takes effect within one period plus one tick).
        """
        self._stop = True

    def run(self, max_ticks: int | None = None) -> None:
        """Run ticks until the tick returns False, ``request_stop``, or ``max_ticks`` ticks.

        The schedule is anchored at ``t0 = clock.now()`` on entry (tick 0 runs at once).
        Counters and stats accumulate over successive calls.  An exception from the tick
        propagates after the counters are updated.
        """
        if max_ticks is not None and max_ticks < 0:
            raise ValueError(f"max_ticks must be >= 0 or None, got {max_ticks}")
        limit = -1 if max_ticks is None else max_ticks
        if limit == 0:
            return
        now_fn = self._clock.now
        wait = self._wait
        tick = self._tick
        record_lateness = self.lateness.record
        record_compute = self.compute.record
        period = self.period_s
        ticks = self._ticks
        t0 = now_fn()
        now = t0
        k = 0
        n = 0
        try:
            while not self._stop:
                due = t0 + k * period
                if now >= due + period:
                    k = self._skip_to(k, now, t0)
                deadline = t0 + k * period
                if now < deadline:
                    start = wait(deadline)
                    if start >= deadline + period:
                        # Frozen or preempted while waiting: the deadlines passed since are
                        # missed now, before this tick (its supervisor counts them).
                        k = self._skip_to(k, start, t0)
                        deadline = t0 + k * period
                else:
                    start = now_fn()
                lateness = start - due  # from the first deadline missed, not the one run
                self.lateness_s = lateness
                record_lateness(lateness)
                keep = tick(k, deadline)
                now = now_fn()
                record_compute(now - start)
                ticks += 1
                self._ticks = ticks
                n += 1
                k += 1
                if not keep or n == limit:
                    break
        finally:
            self._ticks = ticks

    def _wait(self, deadline: float) -> float:
        """Wait for ``deadline`` as the strategy says; the clock's time when done."""
        clock = self._clock
        if self.strategy == "sleep_spin":
            clock.sleep_until(deadline - self.spin_s)
            clock.spin_until(deadline)
        else:
            clock.sleep_until(deadline)
        return clock.now()

    def _skip_to(self, k: int, now: float, t0: float) -> int:
        """Count an overrun at slot ``k`` and return the latest slot whose deadline passed."""
        period = self.period_s
        j = max(k + 1, int((now - t0) / period))
        while t0 + (j + 1) * period <= now:
            j += 1
        while t0 + j * period > now:
            j -= 1
        self._overruns += 1
        self._skipped += j - k
        return j

    def figures(self) -> dict[str, float]:
        """Status figures: rate [Hz], counters, lateness and compute p50/p99/max [us]."""
        lateness = self.lateness.summary()
        compute = self.compute.summary()
        return {
            "rate_hz": self.rate_hz,
            "ticks": float(self.ticks),
            "overruns": float(self.overruns),
            "skipped": float(self.skipped),
            "lateness_p50_us": lateness["p50_us"],
            "lateness_p99_us": lateness["p99_us"],
            "lateness_max_us": lateness["max_us"],
            "compute_p50_us": compute["p50_us"],
            "compute_p99_us": compute["p99_us"],
            "compute_max_us": compute["max_us"],
        }
