"""Wake-up lateness of the fixed-rate loop on this machine, and the loop rate it allows.

The measurement behind ``gripperd latency-test`` and the loop tables of ``bench/``: the
real ``FixedRateLoop`` on the real clock.  ``recommend`` applies the rule for a safe rate,
with a margin of ``SAFETY_FACTOR``; docs/benchmarks.md, *gripperd latency-test*.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from gripperd.loop.clock import MonotonicClock
from gripperd.loop.config import LoopConfig
from gripperd.loop.fixed_rate import FixedRateLoop, Tick
from gripperd.loop.stats import LatencyStats
from hal.hot_path import HOT_PATH

#: Loop rates the recommendation rounds down to [Hz] (the 1-2-5 series).
STANDARD_RATES_HZ: tuple[int, ...] = (100, 200, 500, 1000, 2000, 5000, 10000)
#: Margin of the rule: the period must be this many times ``max lateness + p99 compute``.
SAFETY_FACTOR = 2.0
#: Most ticks kept for the percentiles (8 bytes each: 32 MiB); beyond, the percentiles
#: cover the most recent ticks, the max and the overruns still cover every tick.
MAX_WINDOW = 1 << 22
#: Warm-up before each measurement, not recorded (caches, CPU frequency, first wake-ups).
WARMUP_S = 0.2

RULE = (
    "the highest standard rate ({rates} Hz) whose period is at least {factor:g} x "
    "(max lateness + p99 compute of the control tick)"
)


@dataclass(frozen=True)
class LatenessRun:
    """What one measured run of the loop gave; times in microseconds."""

    rate_hz: float
    strategy: str
    spin_us: float
    wall_s: float
    ticks: int
    overruns: int
    skipped: int
    window: int  # ticks the percentiles cover (every tick unless MAX_WINDOW was reached)
    lateness_p50_us: float
    lateness_p99_us: float
    lateness_p999_us: float
    lateness_max_us: float
    compute_p50_us: float
    compute_p99_us: float
    compute_max_us: float

    @property
    def overruns_per_1e5(self) -> float:
        """Overruns per 10^5 ticks."""
        return self.overruns * 1e5 / max(1, self.ticks)

    def as_dict(self) -> dict[str, Any]:
        """The fields plus ``overruns_per_1e5``, for JSON."""
        out = asdict(self)
        out["overruns_per_1e5"] = self.overruns_per_1e5
        return out


def stats_us(stats: LatencyStats, quantiles: tuple[float, ...]) -> list[float]:
    """The window's ``quantiles`` (percent) [us]; NaN when nothing was recorded."""
    return [stats.percentile(q) * 1e6 for q in quantiles]


def run_from_loop(loop: FixedRateLoop, wall_s: float) -> LatenessRun:
    """The figures of ``loop`` after its runs, which took ``wall_s`` [s] in all."""
    lat50, lat99, lat999 = stats_us(loop.lateness, (50.0, 99.0, 99.9))
    c50, c99 = stats_us(loop.compute, (50.0, 99.0))
    return LatenessRun(
        rate_hz=loop.rate_hz,
        strategy=loop.strategy,
        spin_us=loop.spin_s * 1e6 if loop.strategy == "sleep_spin" else 0.0,
        wall_s=wall_s,
        ticks=loop.ticks,
        overruns=loop.overruns,
        skipped=loop.skipped,
        window=len(loop.lateness),
        lateness_p50_us=lat50,
        lateness_p99_us=lat99,
        lateness_p999_us=lat999,
        lateness_max_us=loop.lateness.max * 1e6,
        compute_p50_us=c50,
        compute_p99_us=c99,
        compute_max_us=loop.compute.max * 1e6,
    )


def make_loop(rate_hz: float, seconds: float, tick: Tick, config: LoopConfig) -> FixedRateLoop:
    """A loop at ``rate_hz`` with ``config``'s strategy and room for ``seconds`` of ticks."""
    window = max(1, min(MAX_WINDOW, math.ceil(seconds * rate_hz)))
    return FixedRateLoop(
        1.0 / rate_hz,
        tick,
        MonotonicClock(),
        strategy=config.sleep,
        spin_s=config.spin_s,
        stats_window=window,
    )


def measure(
    rate_hz: float,
    seconds: float,
    tick: Tick,
    config: LoopConfig,
    *,
    warmup_s: float = WARMUP_S,
    on_loop: Callable[[FixedRateLoop], None] | None = None,
) -> LatenessRun:
    """Run ``tick`` at ``rate_hz`` for ``seconds`` [s] after an unrecorded warm-up.

    ``on_loop(loop)`` is called with the measured loop before it runs (a signal handler
    can then ``request_stop`` it: the figures cover the ticks run so far).
    """
    if warmup_s > 0.0:
        make_loop(rate_hz, warmup_s, tick, config).run(max(1, round(warmup_s * rate_hz)))
    loop = make_loop(rate_hz, seconds, tick, config)
    if on_loop is not None:
        on_loop(loop)
    t0 = time.monotonic()
    loop.run(max(1, round(seconds * rate_hz)))
    return run_from_loop(loop, time.monotonic() - t0)


@dataclass(frozen=True)
class Recommendation:
    """The rule applied to measured figures (rounded to 0.1 us, as printed)."""

    max_lateness_us: float
    compute_p99_us: float
    safety_factor: float
    budget_us: float  # safety_factor * (max_lateness_us + compute_p99_us)
    bound_hz: float  # 1e6 / budget_us: the rule's exact limit
    rate_hz: int | None  # the highest standard rate within the bound; None if none is
    rule: str

    def as_dict(self) -> dict[str, Any]:
        """For JSON."""
        return asdict(self)


def recommend(
    max_lateness_us: float,
    compute_p99_us: float,
    *,
    safety_factor: float = SAFETY_FACTOR,
    rates_hz: tuple[int, ...] = STANDARD_RATES_HZ,
) -> Recommendation:
    """The highest of ``rates_hz`` whose period >= ``safety_factor`` x (lateness + compute)."""
    lateness = round(max(0.0, max_lateness_us), 1)
    compute = round(max(0.0, compute_p99_us), 1)
    budget = safety_factor * (lateness + compute)
    bound = 1e6 / budget if budget > 0 else math.inf
    safe = [r for r in rates_hz if 1e6 / r >= budget]
    rule = RULE.format(rates=", ".join(str(r) for r in rates_hz), factor=safety_factor)
    return Recommendation(
        lateness, compute, safety_factor, budget, bound, max(safe, default=None), rule
    )


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Model", "cpu model"):
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_info() -> dict[str, Any]:
    """What the figures were measured on: CPU, cores, kernel, Python and the hot path
    (compiled or interpreted), date, load."""
    try:
        usable = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        usable = os.cpu_count() or 0
    try:
        load: list[float] | None = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "host": platform.node(),
        "cpu": cpu_model(),
        "cpus": os.cpu_count() or 0,
        "cpus_usable": usable,
        "arch": platform.machine(),
        "kernel": f"{platform.system()} {platform.release()}",
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "hot_path": HOT_PATH.describe(),
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        "loadavg": load,
        "root": hasattr(os, "geteuid") and os.geteuid() == 0,
    }


def machine_line(info: dict[str, Any] | None = None) -> str:
    """``machine_info`` in one line."""
    i = machine_info() if info is None else info
    return (
        f"{i['cpu']}, {i['cpus']} CPUs ({i['arch']}), {i['kernel']}, {i['python']} "
        f"(hot path {i['hot_path']}), {i['date']}, load {i['loadavg']}"
    )
