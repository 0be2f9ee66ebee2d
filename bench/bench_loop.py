"""Wake-up latency of the fixed-rate loop per rate, sleep strategy and spin time.

Run ``python -m bench.bench_loop [--seconds S] [--rates 1000,2000,5000]``.  For every rate,
strategy (``sleep``; ``sleep_spin`` with each ``--spins`` value) and tick (empty, or a
~15 us busy-wait standing in for read -> control -> write) it runs the real loop on
``MonotonicClock`` and prints a markdown table: lateness p50/p99/max [us], overruns per
10^5 ticks, the CPU the loop used [% of one core], the hypervisor's steal time while the
case ran [% of every CPU, /proc/stat] and the time the loop's thread waited runnable on a
run queue [% of wall time, /proc/thread-self/schedstat].  Steal is what no setting in the
guest can remove; run-queue wait is what scheduling priority can.

Every strategy also runs with the thread's timer slack cut from its default (50 us) to
1 ns (``prctl(PR_SET_TIMERSLACK)``, unprivileged).  If ``SCHED_FIFO`` is permitted, a 2 kHz
subset runs again under it (where timer slack does not apply; spins of a whole period or
more are left out, as a never-sleeping FIFO thread starves the CPU's kernel threads);
otherwise the header says it was refused.

The cases run interleaved, round-robin in ``--block`` second blocks, so that a noisy
neighbour's burst hits every case alike instead of ruining one row.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

from gripperd.loop import FixedRateLoop, MonotonicClock, SleepStrategy, Tick

_PR_SET_TIMERSLACK = 29
_PR_GET_TIMERSLACK = 30
_BUSY_S = 15e-6
_FIFO_PRIORITY = 10
_FIFO_RATE_HZ = 2000


@dataclass(frozen=True)
class Case:
    """One benchmark run: rate [Hz], strategy, spin [s], tick kind, timer slack, policy."""

    rate_hz: int
    strategy: SleepStrategy
    spin_s: float
    busy: bool
    slack_ns: int | None = None
    fifo: bool = False


@dataclass(frozen=True)
class Row:
    """The measurement of one ``Case``."""

    case: Case
    ticks: int
    p50_us: float
    p99_us: float
    max_us: float
    overruns_per_1e5: float
    cpu_percent: float
    steal_percent: float
    runq_percent: float


def _prctl() -> Callable[..., int] | None:
    """libc's ``prctl``, or None where ctypes cannot find it."""
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    fn: Callable[..., int] = ctypes.CDLL(name, use_errno=True).prctl
    return fn


def _timer_slack_ns() -> int | None:
    """The calling thread's timer slack [ns], or None if unavailable."""
    prctl = _prctl()
    return None if prctl is None else prctl(_PR_GET_TIMERSLACK, 0, 0, 0, 0)


def _set_timer_slack_ns(ns: int) -> bool:
    """Set the calling thread's timer slack [ns]; True on success."""
    prctl = _prctl()
    return prctl is not None and prctl(_PR_SET_TIMERSLACK, ns, 0, 0, 0) == 0


def _steal_s() -> float:
    """The machine's total CPU steal time [s] (all CPUs), from ``/proc/stat``; 0 if unknown."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _runq_wait_s() -> float:
    """This thread's time spent runnable but waiting for a CPU [s]; 0 if unknown."""
    try:
        with open("/proc/thread-self/schedstat", encoding="ascii") as f:
            return int(f.read().split()[1]) * 1e-9
    except (OSError, IndexError, ValueError):
        return 0.0


def _busy_tick(_k: int, _deadline: float) -> bool:
    """A tick that busy-waits ~15 us, like a read -> control -> write cycle."""
    now = time.monotonic
    end = now() + _BUSY_S
    while now() < end:
        pass
    return True


def _empty_tick(_k: int, _deadline: float) -> bool:
    """A tick that does nothing."""
    return True


class Runner:
    """One case's loop, run block by block so that cases can be interleaved in time."""

    def __init__(self, case: Case, seconds: float, tick: Tick | None = None) -> None:
        """A loop for ``case`` with room in its stats for ``seconds`` [s] of ticks.

        ``tick`` replaces the case's own (empty or ~15 us busy-wait).
        """
        self.case = case
        if tick is None:
            tick = _busy_tick if case.busy else _empty_tick
        self.loop = FixedRateLoop(
            1.0 / case.rate_hz,
            tick,
            MonotonicClock(),
            strategy=case.strategy,
            spin_s=case.spin_s,
            stats_window=max(1, round(seconds * case.rate_hz)),
        )
        self.wall_s = 0.0
        self.cpu_s = 0.0
        self.steal_s = 0.0
        self.runq_s = 0.0

    def block(self, seconds: float, default_slack: int | None) -> None:
        """Run ``seconds`` [s] of ticks with the case's timer slack, then restore it."""
        if self.case.slack_ns is not None:
            _set_timer_slack_ns(self.case.slack_ns)
        try:
            steal0, runq0 = _steal_s(), _runq_wait_s()
            cpu0 = time.thread_time()
            wall0 = time.monotonic()
            self.loop.run(max_ticks=max(1, round(seconds * self.case.rate_hz)))
            self.wall_s += time.monotonic() - wall0
            self.cpu_s += time.thread_time() - cpu0
            self.steal_s += _steal_s() - steal0
            self.runq_s += _runq_wait_s() - runq0
        finally:
            if self.case.slack_ns is not None and default_slack is not None:
                _set_timer_slack_ns(default_slack)

    def row(self) -> Row:
        """The summary of every block run so far."""
        loop = self.loop
        lat = loop.lateness.summary()
        wall = max(self.wall_s, 1e-9)
        return Row(
            self.case,
            loop.ticks,
            lat["p50_us"],
            lat["p99_us"],
            lat["max_us"],
            loop.overruns * 1e5 / max(1, loop.ticks),
            100.0 * self.cpu_s / wall,
            100.0 * self.steal_s / (wall * (os.cpu_count() or 1)),
            100.0 * self.runq_s / wall,
        )


def measure(cases: list[Case], seconds: float, block_s: float) -> list[Row]:
    """Run every case for ``seconds`` [s], interleaved in blocks of ``block_s`` [s].

    Round-robin blocks spread the machine's changing background load evenly over the cases,
    so the rows can be compared with each other.
    """
    default_slack = _timer_slack_ns()
    runners = [Runner(c, seconds) for c in cases]
    rounds = max(1, round(seconds / block_s))
    for _ in range(rounds):
        for runner in runners:
            runner.block(seconds / rounds, default_slack)
    return [r.row() for r in runners]


def cases(rates: list[int], spins_s: list[float], *, fifo: bool) -> list[Case]:
    """Every case of the table; under ``fifo`` only the 2 kHz subset (slack is then 0)."""
    out: list[Case] = []
    slacks: list[int | None] = [None] if fifo else [None, 1]
    for rate in [_FIFO_RATE_HZ] if fifo else rates:
        for busy in (False, True):
            out += [Case(rate, "sleep", 0.0, busy, slack, fifo) for slack in slacks]
            for spin in spins_s:
                if fifo and spin >= 1.0 / rate:
                    continue  # a FIFO thread that never sleeps starves the CPU's kthreads
                out += [Case(rate, "sleep_spin", spin, busy, slack, fifo) for slack in slacks]
    return out


def _enter_fifo() -> str | None:
    """Switch this process to SCHED_FIFO; None on success, else the refusal."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(_FIFO_PRIORITY))
    except (OSError, AttributeError) as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


def _leave_fifo() -> None:
    """Back to SCHED_OTHER."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


def _label(case: Case) -> str:
    """The strategy column: strategy, spin and slack/policy qualifiers."""
    text: str = case.strategy
    if case.strategy == "sleep_spin":
        text += f" {case.spin_s * 1e6:.0f} us"
    if case.slack_ns is not None:
        text += f" (slack {case.slack_ns} ns)"
    return text


def table(rows: list[Row]) -> str:
    """The rows as a markdown table."""
    lines = [
        "| rate Hz | tick | strategy | sched | ticks | lat p50 us | lat p99 us | lat max us "
        "| overruns /1e5 | CPU % | steal % | runq % |",
        "|---:|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        c = r.case
        lines.append(
            f"| {c.rate_hz} | {'15 us' if c.busy else 'empty'} | {_label(c)} "
            f"| {'FIFO' if c.fifo else 'OTHER'} | {r.ticks} | {r.p50_us:.1f} | {r.p99_us:.1f} "
            f"| {r.max_us:.1f} | {r.overruns_per_1e5:.1f} | {r.cpu_percent:.0f} "
            f"| {r.steal_percent:.1f} | {r.runq_percent:.1f} |"
        )
    return "\n".join(lines)


def _parse(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--seconds", type=float, default=3.0, help="wall time per case [s]")
    parser.add_argument("--rates", default="1000,2000,5000", help="comma-separated rates [Hz]")
    parser.add_argument("--spins", default="50,100,200,500", help="comma-separated spin_s [us]")
    parser.add_argument("--block", type=float, default=0.5, help="interleaving block [s]")
    parser.add_argument("--no-fifo", action="store_true", help="do not try SCHED_FIFO")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Run every case, print the table and the environment it ran in."""
    args = _parse(argv)
    rates = [int(r) for r in args.rates.split(",") if r]
    spins_s = [float(s) * 1e-6 for s in args.spins.split(",") if s]
    default_slack = _timer_slack_ns()
    load = os.getloadavg()
    rows = measure(cases(rates, spins_s, fifo=False), args.seconds, args.block)
    refused = "skipped (--no-fifo)" if args.no_fifo else _enter_fifo()
    if refused is None:
        try:
            rows += measure(cases(rates, spins_s, fifo=True), args.seconds, args.block)
        finally:
            _leave_fifo()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load before {load}")
    print(f"{args.seconds} s per case in {args.block} s blocks, round-robin over the cases")
    print(f"default timer slack: {default_slack} ns; SCHED_FIFO: {refused or 'permitted'}\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
