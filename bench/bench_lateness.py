"""Loop lateness on ``sim`` per rate and wait strategy, without and with the real-time set-up.

    python -m bench.bench_lateness [--seconds 6] [--rates 1000,2000,5000] [--block 0.5]

The tick is what ``gripperd run --config config/sim.yaml`` runs: ``ControlTick`` (read,
supervisor checks, three-finger controller, write) on the simulated gripper, holding the
pose, at the case's rate.  Wait strategies (``loop.sleep``, ``loop.spin_s``): ``sleep``;
``sleep_spin`` with a 100 us spin; ``sleep_spin`` with 500 us, the default ``spin_s``,
which at 2 and 5 kHz is a busy-wait of the whole period.

The real-time set-up is ``apply_realtime`` of ``realtime: {sched_fifo_priority: 80,
cpu_affinity: [last CPU], lock_memory: true, gc_freeze: true}``, applied before each of
its case's blocks and undone after (``undo_realtime``); what the system applied and
refused is printed.  SCHED_FIFO with a spin of a whole period is not run: the
configuration refuses it (the thread would never sleep and starve the CPU's kernel
threads).  Without the set-up nothing is changed (SCHED_OTHER, gc enabled, not frozen).

All cases run interleaved, round-robin in ``--block`` second blocks (``bench.bench_loop``),
so a neighbour's burst of load hits every case alike.  Per case: lateness p50/p99/p99.9/max
[us], overruns per 10^5 ticks, deadlines lost, the CPU the loop used [% of one core] and
the hypervisor's steal time [% of all CPUs].
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from bench.bench_loop import Case, Runner, _timer_slack_ns
from bench.common import Section, Stopwatch, base_config, interpreted, machine_line, table, variant
from gripperd import compose
from gripperd.daemon.config import RealtimeConfig
from gripperd.daemon.realtime import RealtimeReport, apply_realtime, undo_realtime
from gripperd.loop import SleepStrategy
from gripperd.loop.tick import ControlTick
from gripperd.schema import GripperdConfig
from hal.hot_path import HOT_PATH
from hal.sim.backend import SimBackend

FIFO_PRIORITY = 80
STRATEGIES: tuple[tuple[SleepStrategy, float], ...] = (
    ("sleep", 0.0),
    ("sleep_spin", 100e-6),
    ("sleep_spin", 500e-6),
)
#: Targets of the earlier issues at 2 kHz on sim.
P99_TARGET_US = 150.0


def realtime_config() -> RealtimeConfig:
    """The set-up measured: FIFO 80, pinned to the last CPU, memory locked, gc frozen."""
    last = (os.cpu_count() or 1) - 1
    return RealtimeConfig(
        sched_fifo_priority=FIFO_PRIORITY, cpu_affinity=(last,), lock_memory=True, gc_freeze=True
    )


@dataclass
class SimLoop:
    """One case's tick on its own simulated gripper."""

    backend: SimBackend
    tick: ControlTick

    @classmethod
    def open(cls, cfg: GripperdConfig) -> SimLoop:
        backend = compose.sim_backend(cfg)
        tick = ControlTick(backend, compose.controller(cfg), compose.supervisor(cfg))
        backend.open()
        tick.start()
        for k in range(200):  # warm-up, not recorded
            tick(k, 0.0)
        return cls(backend, tick)


def _label(strategy: str, spin_s: float) -> str:
    return strategy if strategy == "sleep" else f"{strategy} {spin_s * 1e6:.0f} us"


def plan(rates: Sequence[int]) -> list[tuple[Case, str | None]]:
    """Every case, with the reason it is not run (None: it is)."""
    out: list[tuple[Case, str | None]] = []
    for rt in (False, True):
        for rate in rates:
            for strategy, spin in STRATEGIES:
                never_sleeps = strategy == "sleep_spin" and spin >= 1.0 / rate
                why = (
                    "not run: SCHED_FIFO with a whole-period spin" if rt and never_sleeps else None
                )
                out.append((Case(rate, strategy, spin, True, None, rt), why))
    return out


def run_blocks(runners: Sequence[Runner], seconds: float, block_s: float) -> RealtimeReport | None:
    """Round-robin blocks; the real-time set-up around each RT block.  The first report."""
    rt_cfg = realtime_config()
    default_slack = _timer_slack_ns()
    first: RealtimeReport | None = None
    rounds = max(1, round(seconds / block_s))
    for _ in range(rounds):
        for runner in runners:
            if not runner.case.fifo:
                runner.block(seconds / rounds, default_slack)
                continue
            report = apply_realtime(rt_cfg)
            try:
                runner.block(seconds / rounds, default_slack)
            finally:
                undo_realtime(report)
            first = first or report
    return first


def _row(case: Case, why: str | None, runner: Runner | None) -> dict[str, Any]:
    row: dict[str, Any] = {
        "rate_hz": case.rate_hz,
        "strategy": case.strategy,
        "spin_us": case.spin_s * 1e6,
        "label": _label(case.strategy, case.spin_s),
        "realtime": case.fifo,
        "note": why,
    }
    if runner is None:
        return row
    loop = runner.loop
    r = runner.row()
    return row | {
        "ticks": loop.ticks,
        "wall_s": runner.wall_s,
        "p50_us": r.p50_us,
        "p99_us": r.p99_us,
        "p999_us": loop.lateness.percentile(99.9) * 1e6,
        "max_us": r.max_us,
        "overruns": loop.overruns,
        "overruns_per_1e5": r.overruns_per_1e5,
        "skipped": loop.skipped,
        "cpu_percent": r.cpu_percent,
        "steal_percent": r.steal_percent,
        "lateness_us": [v * 1e6 for v in loop.lateness.window()],
    }


def measure(
    rates: Sequence[int],
    seconds: float,
    block_s: float,
    cases: list[tuple[Case, str | None]] | None = None,
) -> tuple[list[dict[str, Any]], RealtimeReport | None]:
    """Every case (``plan(rates)`` unless given), interleaved; rows as dicts, and the
    first real-time report."""
    base = base_config()
    cases = plan(rates) if cases is None else cases
    sims: list[SimLoop] = []
    runners: list[Runner | None] = []
    try:
        for case, why in cases:
            if why is not None:
                runners.append(None)
                continue
            sims.append(SimLoop.open(variant(base, control={"rate_hz": float(case.rate_hz)})))
            runners.append(Runner(case, seconds, sims[-1].tick))
        report = run_blocks([r for r in runners if r is not None], seconds, block_s)
    finally:
        for sim in sims:
            sim.backend.close()
    rows = [_row(c, why, r) for (c, why), r in zip(cases, runners, strict=True)]
    return rows, report


#: The default wait (``loop.sleep: sleep_spin``, ``loop.spin_s`` 500 us), no RT set-up.
DEFAULT_WAIT: Final = ("sleep_spin", 500e-6)


def default_wait_row(rows: list[dict[str, Any]], rate_hz: int) -> dict[str, Any] | None:
    """The row of the default wait at ``rate_hz`` without the real-time set-up, if run."""
    want = (rate_hz, DEFAULT_WAIT[0], DEFAULT_WAIT[1] * 1e6, False, None)
    keys = ("rate_hz", "strategy", "spin_us", "realtime", "note")
    return next((r for r in rows if tuple(r[k] for k in keys) == want), None)


def default_wait(rate_hz: int, seconds: float, block_s: float) -> dict[str, float]:
    """The default wait alone at ``rate_hz``: p99 lateness [us] and overruns per 1e5
    ticks, for the interpreted figure beside."""
    case = Case(rate_hz, DEFAULT_WAIT[0], DEFAULT_WAIT[1], True, None, False)
    row = measure([], seconds, block_s, [(case, None)])[0][0]
    return {k: row[k] for k in ("p99_us", "overruns_per_1e5", "ticks")}


HEADER = (
    "rate Hz",
    "wait",
    "RT set-up",
    "ticks",
    "p50 us",
    "p99 us",
    "p99.9 us",
    "max us",
    "overruns /1e5",
    "lost",
    "CPU %",
    "steal %",
)


def table_rows(rows: list[dict[str, Any]]) -> list[list[object]]:
    out: list[list[object]] = []
    for r in sorted(rows, key=lambda r: (r["rate_hz"], r["label"], r["realtime"])):
        head: list[object] = [r["rate_hz"], r["label"], "on" if r["realtime"] else "off"]
        if r["note"]:
            out.append([*head, r["note"], *["-"] * (len(HEADER) - 4)])
            continue
        out.append(
            [
                *head,
                r["ticks"],
                f"{r['p50_us']:.1f}",
                f"{r['p99_us']:.1f}",
                f"{r['p999_us']:.1f}",
                f"{r['max_us']:.0f}",
                f"{r['overruns_per_1e5']:.0f}",
                r["skipped"],
                f"{r['cpu_percent']:.0f}",
                f"{r['steal_percent']:.1f}",
            ]
        )
    return out


def plot(rows: list[dict[str, Any]], rate_hz: int, path: Path) -> bool:
    """Complementary CDF of the lateness of every case at ``rate_hz``; False without matplotlib."""
    try:
        import matplotlib  # noqa: PLC0415 - optional

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415
        import numpy as np  # noqa: PLC0415
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for r in rows:
        if r["rate_hz"] != rate_hz or r["note"]:
            continue
        lat = np.sort(np.asarray(r["lateness_us"]))
        if lat.size == 0:
            continue
        ccdf = 1.0 - np.arange(lat.size) / lat.size
        style = "-" if r["realtime"] else "--"
        ax.step(
            np.maximum(lat, 0.1),
            ccdf,
            style,
            where="post",
            label=f"{r['label']}, RT {'on' if r['realtime'] else 'off'}",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("lateness [us]")
    ax.set_ylabel("fraction of ticks later than x")
    ax.set_title(f"Loop wake-up lateness at {rate_hz} Hz on sim")
    ax.axvline(1e6 / rate_hz, color="k", lw=0.8, ls=":")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return True


def section(quick: bool = False, out: Path | None = None) -> Section:
    watch = Stopwatch()
    seconds = 0.3 if quick else 6.0
    block = 0.1 if quick else 0.5
    rates = [1000, 2000, 5000]
    rows, report = measure(rates, seconds, block)
    rt = report.as_dict() if report is not None else {"applied": {}, "refused": {}}
    applied = "; ".join(f"`{k}`: {v}" for k, v in rt["applied"].items()) or "nothing"
    refused = "; ".join(f"`{k}`: {v}" for k, v in rt["refused"].items()) or "nothing"
    two = [r for r in rows if r["rate_hz"] == 2000 and not r["note"]]
    default = default_wait_row(rows, 2000)
    best = min(two, key=lambda r: r["p99_us"]) if two else None
    five = default_wait_row(rows, 5000)
    pure_two: dict[str, float] | None = interpreted(
        "bench.bench_lateness", "default_wait", 2000, seconds, block
    )
    lines = [
        f"`ControlTick` on the simulated gripper (what `gripperd run --config config/sim.yaml` "
        f"runs), {seconds:g} s per case in {block:g} s blocks, round-robin over all cases. "
        "Real-time set-up (RT on): `apply_realtime` of "
        f"`{{sched_fifo_priority: {FIFO_PRIORITY}, cpu_affinity: [{(os.cpu_count() or 1) - 1}], "
        "lock_memory: true, gc_freeze: true}`, around each of its blocks. "
        "`lost`: deadlines that got no tick (the schedule itself cannot drift: deadlines "
        "are `t0 + k * period`). `python -m bench.bench_lateness`.",
        "",
        f"Real-time set-up applied: {applied}.",
        "",
        f"Refused: {refused}.",
        "",
        table(HEADER, table_rows(rows)),
    ]
    data: dict[str, Any] = {
        "seconds_per_case": seconds,
        "block_s": block,
        "realtime": rt,
        "rows": [{k: v for k, v in r.items() if k != "lateness_us"} for r in rows],
    }
    if default is not None:
        met = default["p99_us"] < P99_TARGET_US
        lines += [
            "",
            f"Target (2 kHz on sim, default wait `sleep_spin` 500 us, no drift, p99 lateness < "
            f"{P99_TARGET_US:g} us): **{'met' if met else 'not met'}** (p99 "
            f"{default['p99_us']:.1f} us, max {default['max_us']:.0f} us, "
            f"{default['skipped']} deadlines lost in {default['ticks']} ticks).",
        ]
        data["target_2khz"] = {"p99_us": default["p99_us"], "met": met}
    if best is not None:
        data["best_2khz"] = {
            "label": best["label"],
            "realtime": best["realtime"],
            "p99_us": best["p99_us"],
        }
    if five is not None and pure_two is not None:
        fewer = five["overruns_per_1e5"] < pure_two["overruns_per_1e5"]
        lines += [
            "",
            f"Hot path {HOT_PATH.describe()}.  5 kHz here against 2 kHz interpreted "
            "(`GRIPPERD_PURE=1`, another process, the default wait alone): overruns per 1e5 "
            f"ticks {five['overruns_per_1e5']:.0f} against {pure_two['overruns_per_1e5']:.0f}, "
            f"p99 {five['p99_us']:.1f} against {pure_two['p99_us']:.1f} us: "
            f"**{'fewer' if fewer else 'not fewer'}**.",
        ]
        data["compiled_5khz_vs_interpreted_2khz"] = {
            "five_khz": {k: five[k] for k in ("p99_us", "overruns_per_1e5", "ticks")},
            "interpreted_two_khz": pure_two,
            "fewer": fewer,
        }
    plots = []
    if out is not None and plot(rows, 2000, out / "lateness_2khz.png"):
        plots.append("lateness_2khz.png")
        lines += ["", "![lateness at 2 kHz](lateness_2khz.png)"]
    return Section("lateness", "Loop lateness on sim", "\n".join(lines), data, plots, watch.seconds)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="wall time per case [s]")
    parser.add_argument("--rates", default="1000,2000,5000", help="comma-separated rates [Hz]")
    parser.add_argument("--block", type=float, default=0.5, help="interleaving block [s]")
    args = parser.parse_args(argv)
    rates = [int(r) for r in args.rates.split(",") if r]
    rows, report = measure(rates, args.seconds, args.block)
    print(f"Loop lateness on sim ({machine_line()})\n")
    if report is not None:
        print(f"real-time set-up: {report.as_dict()}\n")
    print(table(HEADER, table_rows(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
