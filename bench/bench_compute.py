"""Per-tick compute for three fingers: controller, CAN codec, sim backend, the whole tick.

    python -m bench.bench_compute [--ticks N]

Each figure is the p50/p99 of ``time.perf_counter_ns`` around one tick's work, unpaced,
with the garbage collector disabled while timing (as after the daemon's ``gc.freeze``):

* ``controller``: ``GripperController.step`` on LVDT samples recorded from a closed-loop
  step on the simulated gripper (``bench.bench_controller``), per coordinates and
  estimator, exact LVDT inverse unless said;
* ``CAN codec``: SYNC encode, the LVDT frames' decode and COMMAND encode
  (``bench.bench_can_codec``), classic (three LVDT frames) and FD (one);
* ``sim backend``: ``write`` + ``read`` of the simulated gripper at 2 kHz
  (``bench.bench_sim``), with ``config/sim.yaml``'s plant (LVDT noise, coil gain errors,
  coil lag, dead time);
* ``whole tick on sim``: ``ControlTick`` (read, supervisor checks, controller, write)
  on ``sim``;
* ``whole daemon tick on sim``: what ``gripperd run`` does per tick on ``sim``: the
  ``Daemon`` around that ``ControlTick`` (e-stop counter, request hint, schedule checks,
  recording hook, watchdog, status publication), enabled, three fingers jogged to a
  target, timed in alternating blocks with the ``ControlTick`` alone
  (``bench.bench_daemon.tick_costs``); void if the daemon did not end enabled and
  unfaulted.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from bench import bench_can_codec, bench_controller, bench_daemon, bench_sim
from bench.bench_daemon import TickCost
from bench.common import (
    Section,
    Stopwatch,
    base_config,
    interpreted,
    machine_line,
    ratio,
    table,
    time_calls,
    variant,
)
from gripperd import compose
from gripperd.commands.latency_test import record_lvdt
from gripperd.loop.tick import ControlTick
from gripperd.schema import GripperdConfig
from hal.hot_path import HOT_PATH
from hal.model.params import FingerParams
from hal.sim.config import SimConfig

#: The target of the earlier issues: controller, three fingers, median below this [us].
CONTROLLER_TARGET_US = 30.0
#: Issue 12's target: the whole daemon tick on sim (supervisor included), p50 below [us].
DAEMON_TICK_TARGET_US = 15.0
#: Alternating blocks of ``ControlTick`` alone and of the ``Daemon`` around it.
DAEMON_BLOCKS = 10
HEADER = ("component", "variant", "p50 [us]", "p99 [us]")
SIDE_HEADER = ("figure", "this run", "interpreted", "interpreted / this")


def controller_rows(cfg: GripperdConfig, ticks: int) -> list[tuple[str, str, float, float]]:
    samples = record_lvdt(cfg, ticks)
    rows = []
    for coords in ("tilt", "polar"):
        for kind in ("sosm", "levant", "filtered_difference"):
            c = variant(cfg, control={"coordinates": coords}, estimator={"kind": kind})
            p50, p99 = bench_controller.time_controller(c, samples)
            rows.append(("controller", f"{coords}, {kind}", p50, p99))
    c = variant(cfg, control={"integral_gain_per_s2": 400.0})
    rows.append(
        ("controller", "tilt, sosm, integral on", *bench_controller.time_controller(c, samples))
    )
    c = variant(cfg, control={"lvdt_inverse": "closed_form"})
    rows.append(
        (
            "controller",
            "tilt, sosm, closed-form LVDT inverse",
            *bench_controller.time_controller(c, samples),
        )
    )
    return rows


def codec_rows(ticks: int) -> list[tuple[str, str, float, float]]:
    counts_per_m = FingerParams().lvdt_counts_per_m
    ours = bench_can_codec.struct_ticks(
        bench_can_codec.make_readings(ticks, counts_per_m), counts_per_m
    )
    return [
        (
            "CAN codec",
            f"{layout}: SYNC + LVDT decode + COMMAND",
            *time_calls(ours[layout][0], ticks),
        )
        for layout in ("classic", "fd")
    ]


def backend_rows(cfg: GripperdConfig, seconds: float) -> list[tuple[str, str, float, float]]:
    rate = 2000.0
    schedule = bench_sim.record(rate, seconds)
    rows = []
    for name, sim in (
        ("config/sim.yaml plant", cfg.hal.sim),
        ("ideal plant", SimConfig()),
    ):
        runs = [bench_sim.time_backend(rate, schedule, sim) for _ in range(2)]
        rows.append(
            (
                "sim backend",
                f"2 kHz, {name}: write + read",
                min(r[0] for r in runs),
                min(r[1] for r in runs),
            )
        )
    return rows


def whole_tick_rows(cfg: GripperdConfig, ticks: int) -> list[tuple[str, str, float, float]]:
    backend = compose.sim_backend(cfg)
    controller = compose.controller(cfg)
    tick = ControlTick(backend, controller, compose.supervisor(cfg))
    with backend:
        tick.start()
        for f in range(3):
            controller.set_target_deg(f, 20.0, 60.0 + 120.0 * f)
        p50, p99 = time_calls(tick, ticks, 0.0)
    return [
        (
            "whole tick on sim",
            "ControlTick: read + supervisor + controller + write (2 kHz)",
            p50,
            p99,
        )
    ]


def daemon_tick(ticks: int) -> TickCost:
    """The daemon's tick on sim, enabled, against ``ControlTick`` alone in the same blocks."""
    return bench_daemon.tick_costs(ticks, DAEMON_BLOCKS, ("enabled",))[0]


def daemon_tick_rows(cost: TickCost) -> list[tuple[str, str, float, float]]:
    """The daemon's tick, and the ``ControlTick`` alone timed in the same blocks (none if
    the timed daemon faulted or left the enabled state: ``cost.fault`` says why)."""
    if cost.fault is not None:
        return []
    what = "enabled, three fingers jogged, alternating blocks with ControlTick alone (2 kHz)"
    return [
        ("whole daemon tick on sim", f"Daemon around ControlTick: {what}", *cost.daemon_us),
        (
            "whole daemon tick on sim",
            "ControlTick alone, in the same blocks",
            *cost.control_tick_us,
        ),
    ]


def headline_figures(ticks: int) -> dict[str, list[float] | None]:
    """p50 and p99 [us] of the default controller, of the whole tick on sim and of the
    whole daemon tick (None if void): the figures ``section`` also gives from the
    interpreted hot path, side by side."""
    cfg = base_config()
    samples = record_lvdt(cfg, ticks)
    tick = whole_tick_rows(cfg, ticks)[0]
    daemon = daemon_tick(ticks)
    return {
        "controller": list(bench_controller.time_controller(cfg, samples)),
        "whole_tick": [tick[2], tick[3]],
        "daemon_tick": None if daemon.fault is not None else list(daemon.daemon_us),
    }


SIDE_FIGURES = (
    ("controller", "controller, default"),
    ("whole_tick", "whole tick on sim (ControlTick)"),
    ("daemon_tick", "whole daemon tick on sim (Daemon around ControlTick)"),
)


def side_by_side(
    compiled: dict[str, list[float] | None], pure: dict[str, list[float] | None] | None
) -> list[tuple[str, str, str, str]]:
    """(figure, this run's p50/p99, interpreted p50/p99, ratio of the p50s)."""
    out = []
    for key, what in SIDE_FIGURES:
        c = compiled.get(key)
        p = None if pure is None else pure.get(key)
        out.append(
            (
                what,
                "-" if c is None else f"{c[0]:.1f} / {c[1]:.1f}",
                "-" if p is None else f"{p[0]:.1f} / {p[1]:.1f}",
                ratio(None if c is None else c[0], None if p is None else p[0]),
            )
        )
    return out


def daemon_why(cost: TickCost) -> str:
    """Where the daemon's tick goes, from the blocks that timed it (the targets' 'why')."""
    if cost.fault is not None:
        return f"void: {cost.fault}"
    return (
        f"ControlTick alone {cost.control_tick_us[0]:.1f} us in the same blocks (compiled) + "
        f"the daemon around it {cost.added_p50_us:.1f} us (gripperd.daemon is interpreted "
        f"Python, not compiled); its status publication, every {cost.publish_every} ticks, "
        f"makes those ticks {cost.publishing_p50_us:.1f} us against {cost.quiet_p50_us:.1f} us"
    )


def section(quick: bool = False) -> Section:
    watch = Stopwatch()
    cfg = base_config()
    ticks = 2000 if quick else 20000
    rows: list[tuple[str, str, float, float]] = []
    rows += controller_rows(cfg, ticks)
    rows += codec_rows(ticks)
    rows += backend_rows(cfg, 0.25 if quick else 2.0)
    tick = whole_tick_rows(cfg, ticks)
    rows += tick
    daemon = daemon_tick(ticks)
    rows += daemon_tick_rows(daemon)
    pure: dict[str, list[float] | None] | None = interpreted(
        "bench.bench_compute", "headline_figures", ticks
    )
    default = rows[0]
    met = default[2] < CONTROLLER_TARGET_US
    compiled: dict[str, list[float] | None] = {
        "controller": [default[2], default[3]],
        "whole_tick": [tick[0][2], tick[0][3]],
        "daemon_tick": None if daemon.fault is not None else list(daemon.daemon_us),
    }
    daemon_p50 = None if daemon.fault is not None else daemon.daemon_us[0]
    daemon_met = None if daemon_p50 is None else daemon_p50 < DAEMON_TICK_TARGET_US
    if daemon_p50 is None:
        daemon_line = f"**void**: {daemon.fault}"
    else:
        daemon_line = (
            f"**{'met' if daemon_met else 'not met'}** ({daemon_p50:.1f} us; {daemon_why(daemon)})"
        )
    body = "\n".join(
        [
            f"Unpaced, {ticks} ticks per figure, gc disabled while timing; three fingers, "
            "the default controller is tilt coordinates, SOSM, exact LVDT inverse. "
            "`python -m bench.bench_compute`.",
            "",
            table(HEADER, rows),
            "",
            f"Hot path {HOT_PATH.describe()}; the same figures from the interpreted modules "
            "(`GRIPPERD_PURE=1`, another process), p50 / p99 [us]:",
            "",
            table(SIDE_HEADER, side_by_side(compiled, pure)),
            "",
            f"Target (controller, three fingers, median < {CONTROLLER_TARGET_US:g} us): "
            f"**{'met' if met else 'not met'}** ({default[2]:.1f} us).",
            "",
            "Target (whole daemon tick on sim, Daemon around ControlTick, supervisor "
            f"included, p50 < {DAEMON_TICK_TARGET_US:g} us): {daemon_line}.",
        ]
    )
    data: dict[str, Any] = {
        "ticks": ticks,
        "rows": [
            dict(zip(("component", "variant", "p50_us", "p99_us"), r, strict=True)) for r in rows
        ],
        "controller_p50_us": default[2],
        "controller_p99_us": default[3],
        "controller_target_met": met,
        "hot_path": HOT_PATH.describe(),
        "interpreted": pure,
        "whole_tick_p50_us": tick[0][2],
        "daemon_tick_us": compiled["daemon_tick"],
        "daemon_tick_met": daemon_met,
        "daemon_tick_fault": daemon.fault,
        "daemon_tick_why": daemon_why(daemon),
    }
    return Section("compute", "Per-tick compute, three fingers", body, data, seconds=watch.seconds)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2000 ticks per figure")
    args = parser.parse_args(argv)
    s = section(args.quick)
    print(f"# {s.title} ({machine_line()})\n\n{s.body}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
