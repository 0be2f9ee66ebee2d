"""``bench.bench_can_latency``'s overrun classification and the FD layout's rate.

No timing here: synthetic ticks whose causes are known, and the budget's arithmetic.
"""

from __future__ import annotations

from dataclasses import replace

from bench.bench_can_latency import (
    ControlSamples,
    classify_overruns,
    control_config,
    highest_budgeted_rate_hz,
)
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
