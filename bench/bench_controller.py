"""Controller compute per tick for three fingers (p50/p99, microseconds).

    python -m bench.bench_controller [--ticks N]

The measurements come from a closed-loop step on the simulated gripper (recorded first),
so the controller runs on realistic LVDT values; only ``GripperController.step`` is timed.
"""

from __future__ import annotations

import argparse
import gc
import time

import numpy as np

from bench.common import base_config, machine_line, percentiles_us, table, variant
from gripperd import compose
from gripperd.commands.latency_test import record_lvdt
from gripperd.schema import GripperdConfig
from hal.types import CoilCommand, Measurement


def time_controller(cfg: GripperdConfig, samples: list[list[float]]) -> tuple[float, float]:
    ctrl = compose.controller(cfg)
    m, cmd = Measurement(), CoilCommand()
    m.lvdt_m[:] = samples[0]
    ctrl.reset(m)
    for f in range(3):
        ctrl.set_target_deg(f, 20.0, 60.0 + 120.0 * f)
    durations = np.empty(len(samples))
    clock = time.perf_counter_ns
    lv = m.lvdt_m
    gc.disable()
    try:
        for i, s in enumerate(samples):
            lv[:] = s
            t0 = clock()
            ctrl.step(m, cmd)
            durations[i] = clock() - t0
    finally:
        gc.enable()
    return percentiles_us(durations)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=20000)
    args = ap.parse_args()
    cfg = base_config()
    samples = record_lvdt(cfg, args.ticks)
    rows = []
    for coords in ("tilt", "polar"):
        for kind in ("sosm", "levant", "filtered_difference"):
            for inverse in ("exact", "closed_form"):
                c = variant(
                    cfg,
                    control={"coordinates": coords, "lvdt_inverse": inverse},
                    estimator={"kind": kind},
                )
                p50, p99 = time_controller(c, samples)
                rows.append((coords, kind, inverse, p50, p99))
    print(f"Controller compute per tick, three fingers ({machine_line()})\n")
    print(table(("coordinates", "estimator", "LVDT inverse", "p50 [us]", "p99 [us]"), rows))


if __name__ == "__main__":
    main()
