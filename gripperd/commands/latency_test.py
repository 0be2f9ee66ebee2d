"""``gripperd latency-test``: how promptly this machine wakes the loop, and the rate it allows.

It runs the fixed-rate loop with the configured real-time set-up and wait on the daemon's
tick (controller and supervisor) on replayed samples, or on an empty tick; it opens no
backend, and states the highest safe rate by the rule of ``gripperd.loop.latency``.
docs/benchmarks.md, *gripperd latency-test*.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any

import structlog

from gripperd import compose
from gripperd.commands.config_options import add_config_options, load_from_args, settings_text
from gripperd.config.overrides import with_keys
from gripperd.control.gripper import GripperController
from gripperd.daemon.realtime import RealtimeReport, apply_realtime, undo_realtime, warn_refusals
from gripperd.errors import GripperdError
from gripperd.logs import configure_logging
from gripperd.loop.clock import SimulatedClock
from gripperd.loop.fixed_rate import FixedRateLoop, Tick
from gripperd.loop.latency import (
    STANDARD_RATES_HZ,
    LatenessRun,
    Recommendation,
    machine_info,
    machine_line,
    measure,
    recommend,
)
from gripperd.loop.replay import ReplayBackend
from gripperd.loop.stats import percentile_of_sorted
from gripperd.loop.tick import ControlTick
from gripperd.progress import Progress
from gripperd.schema import GripperdConfig
from hal.can.config import can_budget

DEFAULT_SECONDS = 10.0
MAX_RATE_HZ = 100_000.0
#: LVDT samples recorded for the control tick (replayed forward, then backward).
RECORDED_TICKS = 4000
#: Unpaced ticks timed for the compute figure of ``--tick empty``.
CALIBRATION_TICKS = 5000
TICK_KINDS = ("controller", "empty")


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "latency-test",
        help="measure this machine's loop wake-up lateness and state the highest safe rate",
        description="Apply the real-time set-up of CONFIG, run the fixed-rate loop with its "
        "wait strategy for S seconds per rate, print the wake-up lateness (p50/p99/p99.9/max), "
        "overruns and compute time, and state the highest loop rate considered safe: the "
        "highest standard rate whose period is at least 2 x (max lateness + p99 compute of "
        "the control tick).  The tick is the daemon's (controller and supervisor) on "
        "replayed LVDT samples: nothing is sent to the gripper.",
        epilog="Example: gripperd latency-test --config config/sim.yaml --seconds 600 "
        "--rate 1000 2000 5000  (the longer the better: minutes, under the normal load)",
    )
    add_config_options(p)
    p.add_argument(
        "--seconds",
        type=float,
        default=DEFAULT_SECONDS,
        metavar="S",
        help=f"measured time per rate (default {DEFAULT_SECONDS:g}; more is better)",
    )
    p.add_argument(
        "--rate",
        type=float,
        nargs="+",
        default=None,
        metavar="HZ",
        help="loop rates to measure (default: control.rate_hz of CONFIG)",
    )
    p.add_argument(
        "--tick",
        choices=TICK_KINDS,
        default="controller",
        help="what each tick runs: the daemon's control tick on replayed samples (default) "
        "or nothing",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress on stderr (by default a thread reads the tick count once a second)",
    )
    p.set_defaults(handler=handle)


# -- the ticks ------------------------------------------------------------------------------------


def record_lvdt(config: GripperdConfig, ticks: int) -> list[list[float]]:
    """LVDT samples of a closed-loop step on the simulated gripper (realistic inputs).

    The daemon's tick on the simulated clock, with the channel maps of ``fingers:``: the
    first sample is the start reading, then one per tick, as the backend read them
    (physical channels), so a tick replaying them sees what this one saw.
    """
    backend = compose.sim_backend(config)
    ctrl = compose.controller(config)
    clock = SimulatedClock()
    tick = ControlTick(
        backend, ctrl, compose.supervisor(config), clock.now, compose.channels(config)
    )
    lvdt = tick.raw.lvdt_m
    out: list[list[float]] = []

    def recording(k: int, deadline_s: float) -> bool:
        keep = tick(k, deadline_s)
        out.append(list(lvdt))
        return keep

    with backend:
        tick.start()
        out.append(list(lvdt))
        _set_targets(ctrl)
        FixedRateLoop(config.control.period_s, recording, clock, strategy="sleep").run(ticks)
    return out


def _set_targets(ctrl: GripperController) -> None:
    for f in range(3):
        ctrl.set_target_deg(f, 20.0, 60.0 + 120.0 * f)


@dataclass
class ReplayedTick:
    """The daemon's tick (``ControlTick``: read, control, supervise, write) on recorded
    LVDT samples (``ReplayBackend``: no gripper is touched, commands are dropped).

    Its first pass repeats the recorded run exactly, since controller and supervisor start
    from the same measurement; ``fault`` says whether the supervisor tripped (later ticks
    then run with the coils off, a little cheaper).
    """

    tick: ControlTick
    backend: ReplayBackend

    @classmethod
    def build(cls, config: GripperdConfig, ticks: int = RECORDED_TICKS) -> ReplayedTick:
        """Record ``ticks`` samples with ``record_lvdt``, and replay them."""
        return cls.from_samples(config, record_lvdt(config, ticks))

    @classmethod
    def from_samples(cls, config: GripperdConfig, samples: list[list[float]]) -> ReplayedTick:
        """The tick of ``config`` on ``samples``, started (its backend open)."""
        backend = ReplayBackend(samples, config.control.period_s, config.hal.read_timeout_s)
        ctrl = compose.controller(config)
        tick = ControlTick(
            backend, ctrl, compose.supervisor(config), time.monotonic, compose.channels(config)
        )
        backend.open()
        tick.start()
        _set_targets(ctrl)
        return cls(tick, backend)

    @property
    def fault(self) -> str | None:
        """The supervisor's latched fault, as ``code: message``, or None."""
        sup = self.tick.supervisor
        return None if sup.fault is None else f"{sup.fault}: {sup.message}"

    def as_tick(self) -> Tick:
        """The loop's tick callable."""
        return self.tick

    def close(self) -> None:
        self.backend.close()

    def time_ticks_us(self, ticks: int) -> list[float]:
        """Durations [us] of ``ticks`` unpaced ticks, sorted."""
        tick, now = self.tick, time.monotonic
        clock = time.perf_counter_ns
        out = [0.0] * ticks
        for i in range(ticks):
            deadline = now()
            t0 = clock()
            tick(i, deadline)
            out[i] = (clock() - t0) / 1e3
        out.sort()
        return out


def empty_tick(_k: int, _deadline: float) -> bool:
    """A tick that does nothing: pure wake-up latency."""
    return True


# -- the command ----------------------------------------------------------------------------------


def _check_args(args: argparse.Namespace, config: GripperdConfig) -> list[float]:
    """The rates to measure; a ``GripperdError`` for the user's mistakes."""
    if not (math.isfinite(args.seconds) and args.seconds > 0):
        raise GripperdError(f"--seconds must be a number of seconds > 0, got {args.seconds:g}")
    rates = [float(r) for r in args.rate] if args.rate else [config.control.rate_hz]
    for r in rates:
        if not (math.isfinite(r) and 0 < r <= MAX_RATE_HZ):
            raise GripperdError(f"--rate must be in (0, {MAX_RATE_HZ:g}] Hz, got {r:g}")
        if args.seconds * r < 1:
            raise GripperdError(f"--seconds {args.seconds:g} at {r:g} Hz is not even one tick")
        loop = config.loop
        if (
            config.realtime.sched_fifo_priority > 0
            and loop.sleep == "sleep_spin"
            and loop.spin_s >= 1.0 / r
        ):
            raise GripperdError(
                f"--rate {r:g}: with SCHED_FIFO (realtime.sched_fifo_priority) and "
                f"loop.sleep: sleep_spin, loop.spin_s {loop.spin_s * 1e6:g} us >= the "
                f"{1e6 / r:g} us period never sleeps: it starves the kernel's threads on that "
                "CPU; use loop.sleep: sleep or a shorter loop.spin_s"
            )
    return rates


def _bus_cap(config: GripperdConfig, rate_hz: float) -> dict[str, Any] | None:
    """For the ``can`` backend: the highest rate the bus budget allows (check-config's rule)."""
    if config.hal.backend != "can":
        return None
    b = can_budget(config.hal.can, rate_hz)
    std = [r for r in STANDARD_RATES_HZ if r <= b.max_rate_hz]
    return {
        "layout": config.hal.can.layout,
        "max_bus_load": config.hal.can.max_bus_load,
        "max_rate_hz": b.max_rate_hz,
        "standard_rate_hz": max(std, default=None),
    }


class _Stopper:
    """SIGINT/SIGTERM stop the measured loop; the ticks run so far are reported."""

    def __init__(self) -> None:
        self.loop: FixedRateLoop | None = None
        self.interrupted = False
        self.runs_done = 0

    def attach(self, loop: FixedRateLoop) -> None:
        self.loop = loop

    def __call__(self, _signum: int, _frame: object) -> None:
        self.interrupted = True
        if self.loop is not None:
            self.loop.request_stop()


class _ProgressThread:
    """Reports the measured time done, from the loop's tick count, every ``EVERY_S``.

    Reading ``loop.ticks`` (an int) from another thread is safe; the thread wakes once a
    second and writes a short line, so the loop's figures barely notice it (``--quiet``:
    no thread at all).
    """

    EVERY_S = 1.0

    def __init__(
        self, stopper: _Stopper, rates: list[float], seconds: float, progress: Progress | None
    ) -> None:
        self.stopper = stopper
        self.rates = rates
        self.seconds = seconds
        self.progress = progress
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="latency-progress", daemon=True)

    def start(self) -> None:
        if self.progress is not None:
            self.progress.restart()  # the ticks are built: the measurement starts
            self._thread.start()

    def stop(self) -> None:
        self._done.set()
        if self._thread.is_alive():
            self._thread.join(5.0)
        if self.progress is not None:
            self.progress.close()

    def _run(self) -> None:
        assert self.progress is not None
        while not self._done.wait(self.EVERY_S):
            i = self.stopper.runs_done
            loop = self.stopper.loop
            if i >= len(self.rates):
                continue
            rate, n = self.rates[i], len(self.rates)
            ticks = loop.ticks if loop is not None else 0  # None: warming up
            done = i * self.seconds + min(self.seconds, ticks / rate)
            self.progress.update(done, f"{rate:g} Hz" + (f", rate {i + 1} of {n}" if n > 1 else ""))


def _measure_all(
    config: GripperdConfig,
    rates: list[float],
    seconds: float,
    kind: str,
    progress: Progress | None = None,
) -> tuple[list[LatenessRun], RealtimeReport, float, str, bool, list[str]]:
    """Every run under the real-time set-up; the tick's compute p99 and its source, and
    the supervisor's trips (``rate: code: message``) during the replays."""
    replays: list[tuple[float, ReplayedTick]] = []
    ticks: list[Tick] = []
    calib: ReplayedTick | None = None
    for r in rates:
        cfg = with_keys(config, control={"rate_hz": r})
        if kind == "controller":
            replays.append((r, ReplayedTick.build(cfg)))
            ticks.append(replays[-1][1].as_tick())
        else:
            ticks.append(empty_tick)
            if calib is None:
                calib = ReplayedTick.build(cfg)
                replays.append((r, calib))
    compute_p99 = math.nan
    source = "measured in the loop"
    if calib is not None:
        compute_p99 = percentile_of_sorted(calib.time_ticks_us(CALIBRATION_TICKS), 99.0)
        source = f"measured in {CALIBRATION_TICKS} unpaced ticks"
    stopper = _Stopper()
    previous = {s: signal.signal(s, stopper) for s in (signal.SIGINT, signal.SIGTERM)}
    reporter = _ProgressThread(stopper, rates, seconds, progress)
    reporter.start()  # before the real-time set-up: it stays under the normal scheduler
    # After the start-up allocations, before the first measured tick (as gripperd run).
    report = apply_realtime(config.realtime)
    runs: list[LatenessRun] = []
    try:
        for r, tick in zip(rates, ticks, strict=True):
            if stopper.interrupted:
                break
            runs.append(measure(r, seconds, tick, config.loop, on_loop=stopper.attach))
            stopper.loop, stopper.runs_done = None, len(runs)
    finally:
        undo_realtime(report)
        reporter.stop()
        for s, h in previous.items():
            signal.signal(s, h)
        for _, replay in replays:
            replay.close()
    if kind == "controller":
        compute_p99 = max((run.compute_p99_us for run in runs), default=math.nan)
    faults = [f"{r:g} Hz: {rt.fault}" for r, rt in replays if rt.fault is not None]
    return runs, report, compute_p99, source, stopper.interrupted, faults


def handle(args: argparse.Namespace) -> int:
    config = load_from_args(args)
    rates = _check_args(args, config)
    configure_logging(config.log.level, config.log.format)
    progress = None if args.quiet else Progress("latency-test", args.seconds * len(rates))
    runs, report, compute_p99, source, interrupted, faults = _measure_all(
        config, rates, args.seconds, args.tick, progress
    )
    if not runs:
        raise GripperdError("interrupted before any measurement")
    warn_refusals(report, structlog.get_logger("gripperd.latency_test"))
    max_lateness = max(run.lateness_max_us for run in runs)
    rec = recommend(max_lateness, compute_p99)
    bus = _bus_cap(config, max(rates))
    final = rec.rate_hz
    if bus is not None and final is not None:
        cap = bus["standard_rate_hz"]
        final = None if cap is None else min(final, cap)
    out = _result(args, config, runs, report, rec, source, bus, final, interrupted, faults)
    if args.json:
        print(json.dumps(out, indent=1, allow_nan=False, default=_json_default))
    else:
        print(_text(out, rec))
    return 0


def _json_default(value: object) -> object:
    raise TypeError(f"not JSON serialisable: {value!r}")


def _finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _warnings(
    config: GripperdConfig,
    report: RealtimeReport,
    seconds: float,
    interrupted: bool,
    faults: list[str],
) -> list[str]:
    out = [
        f"the supervisor latched a fault in the replayed tick ({fault}): the ticks after it "
        "ran with the coils off, so the compute figures may be low"
        for fault in faults
    ]
    if report.refused:
        out.append(
            "the real-time set-up was refused in part ("
            + "; ".join(report.refused.values())
            + "): these figures are those of a process without it; gripperd run would get "
            "the same refusals"
        )
    if config.realtime.sched_fifo_priority == 0:
        out.append(
            "realtime.sched_fifo_priority is 0: the loop ran under the normal scheduler; "
            "on the gripper computer test with the SCHED_FIFO priority the daemon will use"
        )
    if seconds < 60 or interrupted:
        out.append(
            "a short run: the max lateness only grows with the time measured; run for "
            "minutes (e.g. --seconds 600) under the machine's normal load before trusting it"
        )
    return out


def _result(
    args: argparse.Namespace,
    config: GripperdConfig,
    runs: list[LatenessRun],
    report: RealtimeReport,
    rec: Recommendation,
    source: str,
    bus: dict[str, Any] | None,
    final: int | None,
    interrupted: bool,
    faults: list[str],
) -> dict[str, Any]:
    c = config.control
    tick = (
        f"the control tick (read, controller ({c.coordinates}, {config.estimator.kind}), "
        "supervisor, write) on replayed LVDT samples"
        if args.tick == "controller"
        else "empty (does nothing)"
    )
    runs_out = []
    for run in runs:
        d = run.as_dict()
        runs_out.append({k: _finite(v) if isinstance(v, float) else v for k, v in d.items()})
        period_us = 1e6 / run.rate_hz
        runs_out[-1]["period_us"] = period_us
        runs_out[-1]["safe"] = period_us >= rec.budget_us
    return {
        "config": str(args.config),
        "settings": settings_text(args),
        "machine": machine_info(),
        "seconds_per_rate": args.seconds,
        "tick": args.tick,
        "tick_description": tick,
        "loop": {"sleep": config.loop.sleep, "spin_us": config.loop.spin_s * 1e6},
        "realtime": report.as_dict(),
        "runs": runs_out,
        "interrupted": interrupted,
        "compute_source": source,
        "rule": rec.rule,
        "recommendation": {
            k: _finite(v) if isinstance(v, float) else v for k, v in rec.as_dict().items()
        },
        "bus": bus,
        "recommended_rate_hz": final,
        "warnings": _warnings(config, report, args.seconds, interrupted, faults),
    }


def _text(out: dict[str, Any], rec: Recommendation) -> str:
    rt = out["realtime"]
    applied = "; ".join(f"{k}: {v}" for k, v in rt["applied"].items()) or "nothing"
    refused = "; ".join(rt["refused"].values()) or "nothing"
    loop = out["loop"]
    wait = loop["sleep"] + (
        f", spin {loop['spin_us']:g} us" if loop["sleep"] == "sleep_spin" else ""
    )
    lines = [
        f"gripperd latency-test: {out['config']}, {out['seconds_per_rate']:g} s per rate"
        + (" (interrupted)" if out["interrupted"] else ""),
        f"machine: {machine_line(out['machine'])}",
        f"tick: {out['tick_description']}",
        f"loop: {wait}",
        f"real-time set-up applied: {applied}",
        f"real-time set-up refused: {refused}",
        "",
        "| rate Hz | ticks | overruns | lateness p50 us | lateness p99 us | lateness p99.9 us "
        "| lateness max us | compute p50 us | compute p99 us |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in out["runs"]:
        lines.append(
            f"| {r['rate_hz']:g} | {r['ticks']} | {r['overruns']} | {_f(r['lateness_p50_us'])} "
            f"| {_f(r['lateness_p99_us'])} | {_f(r['lateness_p999_us'])} "
            f"| {_f(r['lateness_max_us'])} | {_f(r['compute_p50_us'])} "
            f"| {_f(r['compute_p99_us'])} |"
        )
    lines += [
        "",
        f"rule: {rec.rule}",
        f"max lateness {rec.max_lateness_us:.1f} us + tick compute p99 "
        f"{rec.compute_p99_us:.1f} us ({out['compute_source']}) = "
        f"{rec.max_lateness_us + rec.compute_p99_us:.1f} us; x {rec.safety_factor:g} = "
        f"{rec.budget_us:.1f} us: at most {rec.bound_hz:.1f} Hz",
    ]
    for r in out["runs"]:
        verdict = "safe" if r["safe"] else "NOT safe"
        lines.append(
            f"  {r['rate_hz']:g} Hz: period {r['period_us']:.1f} us against "
            f"{rec.budget_us:.1f} us needed: {verdict}"
        )
    bus = out["bus"]
    if bus is not None:
        lines.append(
            f"bus ({bus['layout']}, max load {bus['max_bus_load']:.0%}): at most "
            f"{bus['max_rate_hz']:.0f} Hz (gripperd check-config)"
        )
    final = out["recommended_rate_hz"]
    lines.append(
        f"highest safe loop rate: {final} Hz"
        if final is not None
        else f"highest safe loop rate: none (not even {STANDARD_RATES_HZ[0]} Hz)"
    )
    lines += [f"warning: {w}" for w in out["warnings"]]
    return "\n".join(lines)


def _f(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}"
