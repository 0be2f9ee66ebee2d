"""What the benchmarks' figures stand on, without timing anything: the overrun
classification of ``bench.bench_can_latency`` (synthetic ticks whose causes are known),
the FD layout's rate (the budget's arithmetic), and ``bench.bench_daemon``'s check that
the daemon it timed was enabled and unfaulted."""

from __future__ import annotations

import time
from dataclasses import replace

from bench.bench_can_latency import (
    ControlSamples,
    classify_overruns,
    control_config,
    highest_budgeted_rate_hz,
)
from bench.bench_daemon import _void
from bench.common import base_config
from gripperd.commands.run import _daemon
from gripperd.daemon.sdnotify import Notifier
from gripperd.daemon.shared import SharedRegion
from hal.can.config import budget_problems, can_budget

PERIOD_S = 1e-3


def _samples(ticks: list[tuple[int, float, float, int]]) -> ControlSamples:
    """Ticks of (slot, end after the deadline [periods], compute [periods], preemptions)."""
    s = ControlSamples.empty(len(ticks))
    for i, (slot, end, compute, preempted) in enumerate(ticks):
        s.slot[i] = slot
        s.deadline_s[i] = slot * PERIOD_S
        s.end_s[i] = (slot + end) * PERIOD_S
        s.compute_ns[i] = round(compute * PERIOD_S * 1e9)
        s.preempted[i] = preempted
    s.n = len(ticks)
    return s


def test_each_overrun_has_one_cause() -> None:
    s = _samples(
        [
            (0, 0.1, 0.01, 0),  # on time
            (1, 2.5, 1.5, 0),  # compute alone over a period: the next slot is 3
            (3, 2.2, 0.01, 0),  # its read ran long: slot 5
            (5, 2.4, 1.2, 1),  # long, but another process ran: slot 7
            (7, 0.2, 0.01, 0),  # ended in time, the loop woke up late: slot 9
            (9, 0.1, 0.01, 0),
        ]
    )
    got = classify_overruns(s, PERIOD_S)
    assert got == {
        "overruns": 4,
        "compute": 1,
        "preempted": 1,
        "io": 1,
        "wakeup": 1,
        "missed": 4,
    }


def test_no_overrun_without_a_skipped_slot() -> None:
    s = _samples([(k, 0.9, 0.9, 0) for k in range(5)])
    assert classify_overruns(s, PERIOD_S)["overruns"] == 0


def test_fd_rate_is_the_highest_the_budget_accepts() -> None:
    cfg = control_config("socketcan", "vcan0")
    can, rate = cfg.hal.can, cfg.control.rate_hz
    assert can.layout == "fd"
    assert rate == highest_budgeted_rate_hz(can)
    assert not budget_problems(can, rate)
    assert budget_problems(can, rate + 1)
    assert rate == int(can_budget(can, rate).max_rate_hz)  # the budget's own, rounded down
    slower = replace(can, data_bitrate=2_000_000)
    assert highest_budgeted_rate_hz(slower) < rate
    assert abs(highest_budgeted_rate_hz(slower) - 2484) <= 1  # docs/can-protocol.md


def test_a_daemon_that_faulted_while_timed_voids_its_figures() -> None:
    cfg = base_config()
    daemon = _daemon(cfg, None, None, Notifier(None), SharedRegion(cfg.loop.stats_window, 0), None)
    with daemon.tick.backend:
        daemon.tick.start()
        daemon.started()
        daemon.apply({"cmd": "enable"})
        daemon(0, time.monotonic())
        assert _void(daemon, "enabled") is None
        assert _void(daemon, "disabled") == "the daemon ended enabled, not disabled"
        daemon(1, 0.0)  # the deadline the bench once gave: the tick stalled since then
        why = _void(daemon, "enabled")
        daemon.stopped()
    assert why is not None
    assert why.startswith("fault stall latched while timing")
