"""Cost of the simulated gripper: the plant per tick, and batch speed against real time.

    python -m bench.bench_sim [--seconds 2] [--rates 1000,2000,5000] [--repeats 3]

For each loop rate, a coil sequence is recorded once from a crude simplex law on the true
state (step targets of 15 deg in turn to three directions, so the fingers move and chatter
as under the real controller); it is then replayed, which reproduces the same trajectory.
Timed, with ``time.perf_counter_ns``:

* ``plant``: the three ``FingerPlant.step`` calls of each tick (p50/p99 per tick [us]) and
  the plant alone as a multiple of real time;
* ``backend``: the whole ``sim`` backend per tick, ``write`` + ``read`` (actuators, dead
  time, plants, LVDTs with quantisation), with the default ``hal.sim`` and with noise,
  pickup and crosstalk on.

The best of ``--repeats`` runs is kept for each figure (the development VM is shared).
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence

from bench.common import (
    ROOT,
    Section,
    Stopwatch,
    base_config,
    interpreted,
    machine_line,
    percentiles_us,
    table,
    variant,
)
from gripperd.compose import run_scenario
from gripperd.scenario.format import load_scenario
from hal.hot_path import HOT_PATH
from hal.model.geometry import TORQUE_DIRECTIONS
from hal.model.kinematics import tilt_from_polar, torque_plane_map
from hal.model.params import FingerParams
from hal.sim.backend import SimBackend
from hal.sim.config import SimConfig
from hal.sim.plant import FingerPlant
from hal.types import N_FINGERS, CoilCommand, Measurement

PARAMS = FingerParams()
C_PER_S = 60.0
TARGET_DEG = 15.0
TARGET_PERIOD_S = 0.25
NOISY = SimConfig(
    lvdt_noise_m=2e-6, disturbance_amplitude_m=1e-6, coil_crosstalk_m_per_n=1e-8, seed=1
)

Schedule = list[tuple[int, int, int]]


def _target(t_s: float, finger: int) -> tuple[float, float]:
    k = int(t_s / TARGET_PERIOD_S) + finger
    return tilt_from_polar(math.radians(TARGET_DEG), 2.0 * math.pi * (k % 3) / 3.0)


def _simplex_coil(plant: FingerPlant, target: tuple[float, float]) -> int:
    """The coil of Eq. 28-29 for ``s* = G(p) (v + c (p - p*))`` (tilt coordinates)."""
    s1 = plant.v1 + C_PER_S * (plant.p1 - target[0])
    s2 = plant.v2 + C_PER_S * (plant.p2 - target[1])
    g1, g2 = torque_plane_map(plant.p1, plant.p2, s1, s2)
    dots = [g1 * d[0] + g2 * d[1] for d in TORQUE_DIRECTIONS]
    return 1 + dots.index(min(dots))


def record(rate_hz: float, seconds: float) -> Schedule:
    """The coils a simplex law on the true state fires, tick by tick."""
    period = 1.0 / rate_hz
    plants = [FingerPlant(PARAMS, period) for _ in range(N_FINGERS)]
    out: Schedule = []
    for k in range(int(seconds * rate_hz)):
        t = k * period
        coils = [_simplex_coil(p, _target(t, f)) for f, p in enumerate(plants)]
        for plant, coil in zip(plants, coils, strict=True):
            plant.step(coil, PARAMS.coil_force_n)
        out.append((coils[0], coils[1], coils[2]))
    return out


def time_plant(rate_hz: float, schedule: Schedule) -> tuple[float, float, float]:
    """(p50 [us], p99 [us], real-time factor) of the three plants' steps per tick."""
    period = 1.0 / rate_hz
    p0, p1, p2 = (FingerPlant(PARAMS, period) for _ in range(N_FINGERS))
    s0, s1, s2 = p0.step, p1.step, p2.step
    force = PARAMS.coil_force_n
    clock = time.perf_counter_ns
    ticks = [0] * len(schedule)
    for k, (c0, c1, c2) in enumerate(schedule):
        t0 = clock()
        s0(c0, force)
        s1(c1, force)
        s2(c2, force)
        ticks[k] = clock() - t0
    # the batch figure: the same replay without the per-tick clock
    p0, p1, p2 = (FingerPlant(PARAMS, period) for _ in range(N_FINGERS))
    s0, s1, s2 = p0.step, p1.step, p2.step
    start = clock()
    for c0, c1, c2 in schedule:
        s0(c0, force)
        s1(c1, force)
        s2(c2, force)
    wall = (clock() - start) / 1e9
    return (*percentiles_us(ticks), len(schedule) * period / wall)


def time_backend(rate_hz: float, schedule: Schedule, sim: SimConfig) -> tuple[float, float, float]:
    """(p50 [us], p99 [us], real-time factor) of ``write`` + ``read`` of the sim backend."""
    clock = time.perf_counter_ns
    cmd, m = CoilCommand(), Measurement()
    ticks = [0] * len(schedule)
    with SimBackend(PARAMS, rate_hz, sim) as backend:
        write, read, coil = backend.write, backend.read, cmd.coil
        for k, (c0, c1, c2) in enumerate(schedule):
            t0 = clock()
            coil[0], coil[1], coil[2] = c0, c1, c2
            write(cmd)
            read(m)
            ticks[k] = clock() - t0
    with SimBackend(PARAMS, rate_hz, sim) as backend:
        write, read, coil = backend.write, backend.read, cmd.coil
        start = clock()
        for c0, c1, c2 in schedule:
            coil[0], coil[1], coil[2] = c0, c1, c2
            write(cmd)
            read(m)
        wall = (clock() - start) / 1e9
    return (*percentiles_us(ticks), len(schedule) / rate_hz / wall)


def _best(runs: Sequence[tuple[float, float, float]]) -> tuple[float, float, float]:
    return (min(r[0] for r in runs), min(r[1] for r in runs), max(r[2] for r in runs))


#: Target of the earlier issues: batch simulation, three fingers at 2 kHz [x real time].
BATCH_TARGET_X = 20.0
#: Issue 12's, for the compiled hot path.
BATCH_COMPILED_TARGET_X = 50.0


def batch_speed(rates: Sequence[float], repeats: int) -> list[dict[str, float]]:
    """The shipped step closed loop on ``config/sim.yaml`` (tilt, SOSM), per rate:
    best and median real-time factor of ``run_scenario`` over ``repeats`` runs."""
    step = load_scenario(ROOT / "config" / "scenarios" / "step.yaml")
    out = []
    for rate in rates:
        cfg = variant(base_config(), control={"rate_hz": rate})
        factors = sorted(run_scenario(cfg, step).realtime_factor for _ in range(repeats))
        out.append({"rate_hz": rate, "best": factors[-1], "median": factors[len(factors) // 2]})
    return out


def section(quick: bool = False, matrix: dict[str, list[float]] | None = None) -> Section:
    """Batch speed: closed loop, plant alone, and the control-quality matrix's runs."""
    watch = Stopwatch()
    rates = [1000.0, 2000.0, 5000.0]
    repeats = 1 if quick else 3
    closed = batch_speed(rates, repeats)
    pure: list[dict[str, float]] | None = interpreted(
        "bench.bench_sim", "batch_speed", rates, repeats
    )
    rows: list[list[object]] = []
    for i, (rate, c) in enumerate(zip(rates, closed, strict=True)):
        schedule = record(rate, 0.1 if quick else 1.0)
        plant = _best([time_plant(rate, schedule) for _ in range(repeats)])
        backend = _best([time_backend(rate, schedule, SimConfig()) for _ in range(repeats)])
        m = sorted((matrix or {}).get(str(int(rate)), []))
        med = f"{m[len(m) // 2]:.1f}x ({m[0]:.1f}-{m[-1]:.1f})" if m else "-"
        rows.append(
            [
                f"{rate:g}",
                f"{c['best']:.1f}x",
                f"{c['median']:.1f}x",
                "-" if pure is None else f"{pure[i]['best']:.1f}x",
                "-" if pure is None else f"{c['best'] / pure[i]['best']:.1f}x",
                med,
                f"{backend[2]:.1f}x",
                f"{plant[2]:.1f}x",
            ]
        )
    two = closed[1]
    met = two["best"] >= BATCH_TARGET_X
    header = [
        "rate Hz",
        "closed loop, best",
        "closed loop, median",
        "closed loop, interpreted, best",
        "compiled / interpreted",
        "matrix runs: median (min-max)",
        "sim backend alone",
        "plant alone",
    ]
    body = "\n".join(
        [
            "Simulated time / wall time, three fingers. *Closed loop*: `run_scenario` of "
            f"config/scenarios/step.yaml on config/sim.yaml (tilt, SOSM), {repeats} run(s), one "
            "process; *matrix runs*: every control-quality simulation at that rate (all "
            "variants; two worker processes in parallel); *sim backend alone* and *plant "
            "alone*: a recorded coil sequence replayed (`python -m bench.bench_sim`).  "
            f"Hot path {HOT_PATH.describe()}; *interpreted*: the same closed loop in a process "
            "with `GRIPPERD_PURE=1`.",
            "",
            table(header, rows),
            "",
            f"Target (three fingers at 2 kHz >= {BATCH_TARGET_X:g}x real time): "
            f"**{'met' if met else 'not met'}** ({two['best']:.1f}x best).",
        ]
    )
    data = {
        "closed_loop": closed,
        "closed_loop_interpreted": pure,
        "hot_path": HOT_PATH.describe(),
        "target_met": met,
        "matrix": matrix or {},
    }
    return Section("speed", "Batch simulation speed", body, data, seconds=watch.seconds)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated time per rate")
    parser.add_argument("--rates", default="1000,2000,5000", help="loop rates [Hz]")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (best kept)")
    args = parser.parse_args(argv)
    rates = [float(r) for r in args.rates.split(",")]
    rows = []
    for rate in rates:
        schedule = record(rate, args.seconds)
        budget_us = 1e6 / rate
        plant = _best([time_plant(rate, schedule) for _ in range(args.repeats)])
        clean = _best([time_backend(rate, schedule, SimConfig()) for _ in range(args.repeats)])
        noisy = _best([time_backend(rate, schedule, NOISY) for _ in range(args.repeats)])
        rows.append([f"{rate:g}", f"{budget_us:.0f}", *plant, *clean, *noisy])
    print(f"# sim plant and backend cost ({machine_line()})\n")
    print(
        f"{args.seconds:g} s simulated per rate, three fingers, best of {args.repeats}; "
        "x RT = simulated time / wall time.\n"
    )
    header = [
        "rate [Hz]", "tick [us]",
        "plant p50 [us]", "plant p99 [us]", "plant x RT",
        "backend p50 [us]", "backend p99 [us]", "backend x RT",
        "noisy p50 [us]", "noisy p99 [us]", "noisy x RT",
    ]  # fmt: skip
    print(table(header, rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
