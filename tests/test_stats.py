"""LatencyStats: the ring buffer's window, count, max and percentiles against numpy."""

from __future__ import annotations

import math
import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gripperd.loop.stats import LatencyStats, percentile_of_sorted, shared_summary

_values = st.lists(
    st.floats(min_value=-1e-3, max_value=1e-2, allow_nan=False, allow_infinity=False),
    min_size=1,
    max_size=300,
)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(values=_values, capacity=st.integers(1, 64), q=st.floats(0.0, 100.0))
def test_percentile_equals_numpy_on_the_window(
    values: list[float], capacity: int, q: float
) -> None:
    stats = LatencyStats(capacity)
    for v in values:
        stats.record(v)
    window = values[-capacity:]
    assert stats.window() == window
    assert stats.percentile(q) == pytest.approx(np.percentile(window, q), rel=1e-12, abs=1e-18)


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(values=_values, capacity=st.integers(1, 64))
def test_count_and_max_cover_every_value_recorded(values: list[float], capacity: int) -> None:
    stats = LatencyStats(capacity)
    for v in values:
        stats.record(v)
    assert stats.count == len(values)
    assert len(stats) == min(len(values), capacity)
    assert stats.max == max(values)


def test_percentiles_at_fixed_points_on_a_wrapped_buffer() -> None:
    rng = np.random.default_rng(7)
    values = rng.exponential(50e-6, size=10_000)
    stats = LatencyStats(4096)
    for v in values:
        stats.record(float(v))
    window = values[-4096:]
    for q in (0.0, 1.0, 50.0, 90.0, 99.0, 99.9, 100.0):
        assert stats.percentile(q) == pytest.approx(np.percentile(window, q), rel=1e-12)


def test_summary_is_in_microseconds() -> None:
    stats = LatencyStats(100)
    for i in range(101):
        stats.record(i * 1e-6)
    summary = stats.summary()
    assert summary["count"] == 101
    assert summary["p50_us"] == pytest.approx(np.percentile(np.arange(1, 101), 50))
    assert summary["p99_us"] == pytest.approx(np.percentile(np.arange(1, 101), 99))
    assert summary["max_us"] == pytest.approx(100.0)


def test_empty_stats_are_nan() -> None:
    stats = LatencyStats(8)
    assert stats.count == 0
    assert len(stats) == 0
    assert math.isnan(stats.max)
    assert math.isnan(stats.percentile(50))
    assert all(math.isnan(v) for k, v in stats.summary().items() if k != "count")


def test_reset_forgets_values() -> None:
    stats = LatencyStats(4)
    for v in (5.0, 6.0, 7.0):
        stats.record(v)
    stats.reset()
    stats.record(1.0)
    assert stats.count == 1
    assert stats.max == 1.0
    assert stats.window() == [1.0]


def test_invalid_arguments_are_rejected() -> None:
    with pytest.raises(ValueError, match="capacity"):
        LatencyStats(0)
    stats = LatencyStats(4)
    stats.record(1.0)
    with pytest.raises(ValueError, match="percentile"):
        stats.percentile(100.5)
    with pytest.raises(ValueError, match="percentile"):
        stats.percentile(-1.0)


def test_recording_does_not_grow_memory() -> None:
    stats = LatencyStats(1024)
    values = [i * 1e-7 for i in range(100_000)]
    record = stats.record
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        for v in values:
            record(v)
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert after - before < 1024
    assert peak - before < 4096


def test_max_keeps_the_worst_value_after_it_leaves_the_window() -> None:
    stats = LatencyStats(4)
    for v in (9e-3, 1e-6, 2e-6, 3e-6, 4e-6, 5e-6):
        stats.record(v)
    assert stats.window() == [2e-6, 3e-6, 4e-6, 5e-6]
    assert stats.percentile(100) == 5e-6
    assert stats.max == 9e-3
    assert stats.summary()["max_us"] == pytest.approx(9000.0)


def test_statistics_kept_in_shared_memory_read_the_same_from_outside() -> None:
    """The control process reads the loop's statistics from the shared mapping."""
    shared = memoryview(bytearray(8 * (64 + 2))).cast("d")
    stats = LatencyStats(64, shared)
    mine = LatencyStats(64)
    values = [((i * 37) % 101) * 1e-6 for i in range(150)]  # wraps the window
    for v in values:
        stats.record(v)
        mine.record(v)
    assert shared_summary(shared) == mine.summary() == stats.summary()
    assert shared_summary(shared)["max_us"] == pytest.approx(100.0)
    stats.reset()
    assert shared_summary(shared)["count"] == 0.0
    assert math.isnan(shared_summary(shared)["p50_us"])


@given(_values, st.floats(min_value=0.0, max_value=100.0))
def test_percentile_of_a_sorted_list_is_numpys_linear(values: list[float], q: float) -> None:
    """The one percentile helper: the latency test's sorted lists and the stats' arrays."""
    got = percentile_of_sorted(sorted(values), q)
    assert got == pytest.approx(np.percentile(values, q), rel=1e-12, abs=1e-18)


def test_the_percentile_of_nothing_is_nan() -> None:
    assert math.isnan(percentile_of_sorted([], 50.0))
