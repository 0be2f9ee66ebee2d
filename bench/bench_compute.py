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
* ``whole tick on sim``: what ``gripperd run`` does per tick on ``sim``: ``ControlTick``
  (read, supervisor checks, controller, write).
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from bench import bench_can_codec, bench_controller, bench_sim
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


def headline_figures(ticks: int) -> dict[str, list[float]]:
    """p50 and p99 [us] of the default controller and of the whole tick on sim: the
    figures ``section`` also gives from the interpreted hot path, side by side."""
    cfg = base_config()
    samples = record_lvdt(cfg, ticks)
    tick = whole_tick_rows(cfg, ticks)[0]
    return {
        "controller": list(bench_controller.time_controller(cfg, samples)),
        "whole_tick": [tick[2], tick[3]],
    }


def side_by_side(
    rows: Sequence[tuple[str, str, float, float]], pure: dict[str, list[float]] | None
) -> list[tuple[str, str, str, str]]:
    """(figure, compiled p50/p99, interpreted p50/p99, ratio of the p50s)."""
    compiled = {"controller": rows[0], "whole_tick": rows[-1]}
    out = []
    for key, what in (("controller", "controller, default"), ("whole_tick", "whole tick on sim")):
        c = compiled[key]
        p = None if pure is None else pure[key]
        out.append(
            (
                what,
                f"{c[2]:.1f} / {c[3]:.1f}",
                "-" if p is None else f"{p[0]:.1f} / {p[1]:.1f}",
                ratio(c[2], None if p is None else p[0]),
            )
        )
    return out


def section(quick: bool = False) -> Section:
    watch = Stopwatch()
    cfg = base_config()
    ticks = 2000 if quick else 20000
    rows: list[tuple[str, str, float, float]] = []
    rows += controller_rows(cfg, ticks)
    rows += codec_rows(ticks)
    rows += backend_rows(cfg, 0.25 if quick else 2.0)
    rows += whole_tick_rows(cfg, ticks)
    pure: dict[str, list[float]] | None = interpreted(
        "bench.bench_compute", "headline_figures", ticks
    )
    default = rows[0]
    met = default[2] < CONTROLLER_TARGET_US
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
            table(
                ("figure", "this run", "interpreted", "interpreted / this"),
                side_by_side(rows, pure),
            ),
            "",
            f"Target (controller, three fingers, median < {CONTROLLER_TARGET_US:g} us): "
            f"**{'met' if met else 'not met'}** ({default[2]:.1f} us).",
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
        "whole_tick_p50_us": rows[-1][2],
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
