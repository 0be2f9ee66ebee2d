"""FixedRateLoop: absolute deadlines, overrun policy, stopping, stats; clocks."""

from __future__ import annotations

import dataclasses
import itertools
import math
import threading
import time
import tracemalloc
from fractions import Fraction

import pytest

from gripperd.loop import FixedRateLoop, LoopConfig, MonotonicClock, SimulatedClock
from gripperd.loop.clock import Clock

T0 = 123_456.789  # a realistic CLOCK_MONOTONIC reading [s]: large, so float rounding shows


def _forever(_k: int, _deadline: float) -> bool:
    """A tick that never asks to stop."""
    return True


def _until_3(k: int, _deadline: float) -> bool:
    """A tick that asks to stop after slot 3."""
    return k < 3


class RecordingClock(SimulatedClock):
    """A SimulatedClock that logs every wait as ("sleep" | "spin", t)."""

    def __init__(self, start_s: float = 0.0) -> None:
        super().__init__(start_s)
        self.calls: list[tuple[str, float]] = []

    def sleep_until(self, t: float) -> None:
        self.calls.append(("sleep", t))
        super().sleep_until(t)

    def spin_until(self, t: float) -> None:
        self.calls.append(("spin", t))
        super().spin_until(t)


# -- absolute deadlines ------------------------------------------------------------------


@pytest.mark.slow
def test_no_drift_over_1e5_ticks() -> None:
    n = 100_000
    period = 1.0 / 3000.0  # not representable: an accumulated schedule drifts
    clock = SimulatedClock(T0)
    deadlines = [0.0] * n
    starts = [0.0] * n

    def tick(k: int, deadline: float) -> bool:
        deadlines[k] = deadline
        starts[k] = clock.now()
        return True

    loop = FixedRateLoop(period, tick, clock, strategy="sleep", spin_s=0.0)
    loop.run(max_ticks=n)

    assert loop.ticks == n
    assert loop.overruns == 0
    assert loop.skipped == 0
    exact_period = Fraction(period)
    worst = 0.0
    for k in range(n):
        assert deadlines[k] == T0 + k * period
        exact = Fraction(T0) + k * exact_period
        worst = max(worst, abs(float(Fraction(deadlines[k]) - exact)) / math.ulp(deadlines[k]))
    assert worst <= 1.0  # within one ulp of the exact t0 + k * period, at every k
    assert starts == deadlines  # the simulated clock wakes exactly at each deadline
    assert loop.lateness.max == 0.0


def test_an_accumulated_schedule_would_fail_the_drift_bound() -> None:
    """The drift test above can fail: summing periods drifts far more than one ulp."""
    period = 1.0 / 3000.0
    t = T0
    for _ in range(100_000):
        t += period
    exact = Fraction(T0) + 100_000 * Fraction(period)
    assert abs(float(Fraction(t) - exact)) > 100 * math.ulp(t)


def test_tick_gets_consecutive_indices_and_deadlines() -> None:
    clock = SimulatedClock(10.0)
    seen: list[tuple[int, float]] = []

    def tick(k: int, deadline: float) -> bool:
        seen.append((k, deadline))
        return True

    FixedRateLoop(0.5, tick, clock, strategy="sleep", spin_s=0.0).run(max_ticks=4)
    assert seen == [(0, 10.0), (1, 10.5), (2, 11.0), (3, 11.5)]


# -- overruns ----------------------------------------------------------------------------


def _charging_loop(
    period: float, cost: dict[int, float], clock: SimulatedClock
) -> tuple[FixedRateLoop, list[int], list[float]]:
    """A loop whose tick ``k`` charges ``cost[k]`` periods; logs indices and the lateness
    behind the deadline each tick was given (the slot run)."""
    indices: list[int] = []
    lateness: list[float] = []

    def tick(k: int, deadline: float) -> bool:
        indices.append(k)
        lateness.append(clock.now() - deadline)
        clock.advance(cost.get(k, 0.0) * period)
        return True

    return FixedRateLoop(period, tick, clock, strategy="sleep", spin_s=0.0), indices, lateness


def _honest_lateness(loop: FixedRateLoop) -> list[float]:
    """The loop's own lateness figures, oldest first (from the first deadline missed)."""
    return loop.lateness.window()


def test_overrun_skips_missed_deadline_and_counts_it() -> None:
    period = 2.0**-10  # binary fractions: the simulated times are exact
    clock = SimulatedClock(0.0)
    loop, indices, lateness = _charging_loop(period, {10: 2.5}, clock)
    loop.run(max_ticks=20)

    assert loop.overruns == 1
    assert loop.skipped == 1
    assert indices == [*range(11), *range(12, 21)]  # slot 11 skipped, no burst
    assert lateness[11] == pytest.approx(0.5 * period)  # slot 12 runs at once, late
    assert all(lat == 0.0 for i, lat in enumerate(lateness) if i != 11)
    # Honest lateness: slot 11 was due at 11 periods, the next tick started at 12.5.
    honest = _honest_lateness(loop)
    assert honest[11] == pytest.approx(1.5 * period)
    assert all(lat == 0.0 for i, lat in enumerate(honest) if i != 11)
    assert loop.lateness.max == pytest.approx(1.5 * period)


def test_long_overrun_skips_every_passed_deadline_but_the_latest() -> None:
    period = 2.0**-10
    clock = SimulatedClock(0.0)
    loop, indices, lateness = _charging_loop(period, {3: 7.25}, clock)
    loop.run(max_ticks=6)

    assert loop.overruns == 1
    assert loop.skipped == 6  # slots 4..9 lost, slot 10 runs
    assert indices == [0, 1, 2, 3, 10, 11]
    assert lateness[4] == pytest.approx(0.25 * period)
    assert lateness[5] == 0.0
    assert _honest_lateness(loop)[4] == pytest.approx(6.25 * period)  # slot 4 was due


def test_persistent_overruns_never_burst() -> None:
    period = 2.0**-10
    clock = SimulatedClock(0.0)
    loop, indices, lateness = _charging_loop(period, dict.fromkeys(range(10_000), 1.5), clock)
    loop.run(max_ticks=2000)

    # Pattern per 3 periods: tick on time, tick 0.5 late, one slot skipped.
    assert loop.overruns == 999
    assert loop.skipped == 999
    assert indices[-1] == 2000 + 999 - 1
    assert max(lateness) == pytest.approx(0.5 * period)
    # The skipped slot's tick starts a whole period after the slot's deadline.
    assert loop.lateness.max == pytest.approx(1.0 * period)
    assert all(b > a for a, b in itertools.pairwise(indices))


def test_late_tick_within_a_period_is_not_an_overrun() -> None:
    period = 2.0**-10
    clock = SimulatedClock(0.0)
    loop, indices, lateness = _charging_loop(period, {2: 1.25}, clock)
    loop.run(max_ticks=5)

    assert loop.overruns == 0
    assert loop.skipped == 0
    assert indices == [0, 1, 2, 3, 4]
    assert lateness[3] == pytest.approx(0.25 * period)
    assert lateness[4] == 0.0
    assert _honest_lateness(loop) == lateness  # no skip: the same figures


def test_a_frozen_loop_reports_the_whole_freeze_as_lateness() -> None:
    """A process stopped for 2 s (SIGSTOP) at 2 kHz: 4000 deadlines missed, lateness 2 s."""
    period = 2.0**-11
    clock = SimulatedClock(0.0)
    seen: list[float] = []
    loop: FixedRateLoop

    def tick(k: int, deadline: float) -> bool:
        seen.append(loop.lateness_s)
        if k == 5:
            clock.advance(2.0)  # frozen inside the tick
        return True

    loop = FixedRateLoop(period, tick, clock, strategy="sleep", spin_s=0.0)
    loop.run(max_ticks=8)
    assert loop.overruns == 1
    assert loop.skipped == 4096 - 1  # every deadline of the 2 s but the one run at once
    assert seen[6] == pytest.approx(2.0 - period)  # slot 6 was due one period after 5
    assert loop.lateness.max == pytest.approx(2.0 - period)


def test_a_loop_frozen_while_waiting_counts_the_missed_deadlines_before_the_tick() -> None:
    """Stopped in the wait before slot 6 (SIGSTOP between two ticks): the tick that runs
    next is given the latest slot, and the loop's counters already hold the deadlines it
    missed, so that the status published from that tick (a stall fault) shows them."""
    period = 2.0**-11
    seen: list[tuple[int, int, int]] = []
    loop: FixedRateLoop

    class FreezingClock(SimulatedClock):
        def sleep_until(self, t: float) -> None:
            super().sleep_until(t)
            if len(seen) == 6:
                self.advance(2.0)  # frozen while waiting for slot 6

    clock = FreezingClock(0.0)

    def tick(k: int, deadline: float) -> bool:
        seen.append((k, loop.overruns, loop.skipped))
        assert deadline == k * period
        return True

    loop = FixedRateLoop(period, tick, clock, strategy="sleep", spin_s=0.0)
    loop.run(max_ticks=8)
    assert seen[5] == (5, 0, 0)
    assert seen[6] == (6 + 4096, 1, 4096)  # slot 6's deadline and 4095 more, all missed
    assert seen[7] == (6 + 4096 + 1, 1, 4096)
    assert loop.lateness.max == pytest.approx(2.0)  # from slot 6's deadline


# -- stopping ----------------------------------------------------------------------------


def test_request_stop_from_the_tick_ends_the_loop() -> None:
    holder: list[FixedRateLoop] = []

    def tick(k: int, deadline: float) -> bool:
        if k == 5:
            holder[0].request_stop()
        return True

    loop = FixedRateLoop(1e-3, tick, SimulatedClock(), strategy="sleep", spin_s=0.0)
    holder.append(loop)
    loop.run(max_ticks=1000)  # the bound only keeps a broken stop from hanging the suite
    assert loop.ticks == 6
    assert loop.stop_requested
    loop.run(max_ticks=1000)  # a stopped loop stays stopped
    assert loop.ticks == 6


def test_request_stop_from_another_thread_ends_a_real_loop() -> None:
    loop = FixedRateLoop(1e-3, _forever, MonotonicClock(), strategy="sleep", spin_s=0.0)
    timer = threading.Timer(0.05, loop.request_stop)
    timer.start()
    try:
        loop.run(max_ticks=5000)  # 5 s: the bound only keeps a broken stop from hanging
    finally:
        timer.cancel()
    assert 10 < loop.ticks < 5000


def test_tick_returning_false_ends_the_loop() -> None:
    loop = FixedRateLoop(1e-3, _until_3, SimulatedClock(), strategy="sleep", spin_s=0.0)
    loop.run(max_ticks=100)
    assert loop.ticks == 4


def test_max_ticks_bounds_each_run_and_counters_accumulate() -> None:
    clock = SimulatedClock()
    loop = FixedRateLoop(1e-3, _forever, clock, strategy="sleep", spin_s=0.0)
    loop.run(max_ticks=17)
    assert loop.ticks == 17
    assert clock.now() == pytest.approx(16e-3)
    loop.run(max_ticks=0)
    assert loop.ticks == 17
    loop.run(max_ticks=3)
    assert loop.ticks == 20
    assert loop.lateness.count == 20
    with pytest.raises(ValueError, match="max_ticks"):
        loop.run(max_ticks=-1)


def test_tick_exception_propagates_with_counters_updated() -> None:
    def tick(k: int, deadline: float) -> bool:
        if k == 4:
            raise RuntimeError("hal fault")
        return True

    loop = FixedRateLoop(1e-3, tick, SimulatedClock(), strategy="sleep", spin_s=0.0)
    with pytest.raises(RuntimeError, match="hal fault"):
        loop.run(max_ticks=1000)
    assert loop.ticks == 4


# -- strategies, stats, config -----------------------------------------------------------


def test_sleep_spin_sleeps_to_spin_before_the_deadline_then_spins() -> None:
    clock = RecordingClock(0.0)
    loop = FixedRateLoop(1e-3, _forever, clock, strategy="sleep_spin", spin_s=200e-6)
    loop.run(max_ticks=3)
    expected = [("sleep", 1e-3 - 200e-6), ("spin", 1e-3), ("sleep", 2e-3 - 200e-6), ("spin", 2e-3)]
    assert [c for c, _ in clock.calls] == [c for c, _ in expected]
    assert [t for _, t in clock.calls] == pytest.approx([t for _, t in expected])


def test_sleep_strategy_never_spins() -> None:
    clock = RecordingClock(0.0)
    FixedRateLoop(1e-3, _forever, clock, strategy="sleep", spin_s=200e-6).run(max_ticks=3)
    assert clock.calls == [("sleep", 1e-3), ("sleep", 2e-3)]


def test_figures_report_rate_counters_and_microseconds() -> None:
    clock = SimulatedClock()

    def tick(k: int, deadline: float) -> bool:
        clock.advance(100e-6)
        return True

    loop = FixedRateLoop(1 / 2000, tick, clock, strategy="sleep", spin_s=0.0)
    loop.run(max_ticks=50)
    figures = loop.figures()
    assert figures["rate_hz"] == pytest.approx(2000.0)
    assert figures["ticks"] == 50
    assert figures["overruns"] == 0
    assert figures["skipped"] == 0
    for key in ("lateness_p50_us", "lateness_p99_us", "lateness_max_us"):
        assert figures[key] == 0.0
    for key in ("compute_p50_us", "compute_p99_us", "compute_max_us"):
        assert figures[key] == pytest.approx(100.0)


def test_figures_of_a_loop_that_never_ran() -> None:
    figures = FixedRateLoop(1e-3, _forever, SimulatedClock()).figures()
    assert figures["ticks"] == 0
    assert math.isnan(figures["lateness_p99_us"])


def test_stats_window_bounds_memory_not_counts() -> None:
    loop = FixedRateLoop(
        1e-3, _forever, SimulatedClock(), strategy="sleep", spin_s=0.0, stats_window=8
    )
    loop.run(max_ticks=100)
    assert loop.lateness.count == 100
    assert len(loop.lateness) == 8
    assert loop.compute.capacity == 8


@pytest.mark.slow
def test_the_loop_does_not_grow_memory_per_tick() -> None:
    clock = SimulatedClock(T0)
    loop = FixedRateLoop(
        1e-3, _forever, clock, strategy="sleep_spin", spin_s=1e-4, stats_window=256
    )
    loop.run(max_ticks=10)  # warm up: bind code paths before tracing
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        loop.run(max_ticks=50_000)
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert loop.ticks == 50_010
    assert after - before < 2048
    assert peak - before < 8192


def test_invalid_arguments_are_rejected() -> None:
    clock = SimulatedClock()
    with pytest.raises(ValueError, match="period_s"):
        FixedRateLoop(0.0, _forever, clock)
    with pytest.raises(ValueError, match="period_s"):
        FixedRateLoop(math.inf, _forever, clock)
    with pytest.raises(ValueError, match="strategy"):
        FixedRateLoop(1e-3, _forever, clock, strategy="busy")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="spin_s"):
        FixedRateLoop(1e-3, _forever, clock, strategy="sleep_spin", spin_s=-1e-6)
    with pytest.raises(ValueError, match="capacity"):
        FixedRateLoop(1e-3, _forever, clock, stats_window=0)


def test_from_config_uses_the_config() -> None:
    config = LoopConfig(sleep="sleep", spin_s=30e-6, stats_window=16)
    loop = FixedRateLoop.from_config(1 / 1000, _forever, config, SimulatedClock())
    assert (loop.strategy, loop.spin_s, loop.lateness.capacity) == ("sleep", 30e-6, 16)
    default = FixedRateLoop(1 / 1000, _forever, SimulatedClock())
    assert (default.strategy, default.spin_s) == (LoopConfig().sleep, LoopConfig().spin_s)


def test_loop_config_fields_are_documented_and_bounded() -> None:
    fields = {f.name: f for f in dataclasses.fields(LoopConfig)}
    assert set(fields) == {"sleep", "spin_s", "stats_window"}
    for f in fields.values():
        assert f.metadata["doc"]
    assert fields["spin_s"].metadata["unit"] == "s"
    assert fields["spin_s"].metadata["ge"] == 0
    assert fields["stats_window"].metadata["gt"] == 0
    config = LoopConfig()
    assert config.sleep in ("sleep", "sleep_spin")
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.spin_s = 1.0  # type: ignore[misc]


# -- clocks ------------------------------------------------------------------------------


def test_simulated_clock_jumps_forward_only() -> None:
    clock = SimulatedClock(5.0)
    clock.sleep_until(4.0)
    assert clock.now() == 5.0
    clock.spin_until(6.0)
    assert clock.now() == 6.0
    clock.advance(0.5)
    assert clock.now() == 6.5
    with pytest.raises(ValueError, match="advance"):
        clock.advance(-1.0)


def test_clocks_satisfy_the_protocol() -> None:
    clocks: list[Clock] = [MonotonicClock(), SimulatedClock()]
    assert all(c.now() >= 0.0 for c in clocks)


def test_monotonic_clock_never_wakes_early() -> None:
    clock = MonotonicClock()
    target = clock.now() + 5e-3
    clock.sleep_until(target)
    assert clock.now() >= target
    target = clock.now() + 1e-3
    clock.spin_until(target)
    assert clock.now() >= target
    before = time.monotonic()
    clock.sleep_until(before - 1.0)  # a past deadline returns at once
    assert time.monotonic() - before < 0.1


@pytest.mark.parametrize(("strategy", "spin_s"), [("sleep", 0.0), ("sleep_spin", 100e-6)])
def test_real_clock_200_ticks_at_1khz_take_about_200_ms(strategy: str, spin_s: float) -> None:
    deadlines: list[float] = []

    def tick(_k: int, deadline: float) -> bool:
        deadlines.append(deadline)
        return True

    loop = FixedRateLoop(
        1e-3,
        tick,
        MonotonicClock(),
        strategy=strategy,  # type: ignore[arg-type]
        spin_s=spin_s,
    )
    start = time.monotonic()
    loop.run(max_ticks=200)
    elapsed = time.monotonic() - start
    assert loop.ticks == 200
    assert 0.198 <= elapsed < 2.0  # the 200th tick starts 199 ms after the first, at earliest
    assert min(loop.lateness.window()) >= 0.0  # no tick ever starts before its deadline
    assert deadlines[-1] - deadlines[0] == pytest.approx(0.199 + 1e-3 * loop.skipped)
