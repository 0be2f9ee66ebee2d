"""Garbage-collector pauses in the controller's tick, with and without ``gc.freeze()``.

    python -m bench.bench_gc [--ticks N] [--heap N]

Builds what the daemon builds at start-up (config, controller, simulated backend, and
``--heap`` extra long-lived container objects standing in for a larger process: CAN
codec tables, structlog, the control socket), then runs the read -> control -> write
tick unpaced (pacing does not change the collector's work) under each gc strategy:
collections per 10^5 ticks and their pauses per generation, timed with ``gc.callbacks``,
the slowest tick, and what one full ``gc.collect()`` then takes (the pause the loop
thread waits for on the GIL when any thread's allocations trigger a full collection).
Each tick keeps one small list (a trace row) unless ``--no-keep``: the controller's own
tick allocates nothing that survives, so without it no collection runs at all.
Generation 2 (full) collections scan every tracked object that is not frozen: that is
what ``gc.freeze()`` removes.
"""

from __future__ import annotations

import argparse
import gc
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bench.common import base_config, machine_line, table
from gripperd import compose
from hal.types import CoilCommand, Measurement


@dataclass
class _Pauses:
    by_gen: dict[int, list[float]] = field(default_factory=lambda: {0: [], 1: [], 2: []})
    _t0: float = 0.0

    def callback(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            self.by_gen[info["generation"]].append((time.perf_counter() - self._t0) * 1e6)


def _strategies() -> dict[str, tuple[Callable[[], None], Callable[[], None]]]:
    def none() -> None:
        pass

    def freeze() -> None:
        gc.collect()
        gc.freeze()

    def freeze_disable() -> None:
        freeze()
        gc.disable()

    def undo() -> None:
        gc.enable()
        gc.unfreeze()

    return {
        "gc enabled, no freeze (Python default)": (none, undo),
        "gc.freeze(), gc enabled": (freeze, undo),
        "gc.freeze(), gc.disable()": (freeze_disable, undo),
    }


def run(
    ticks: int, keep: bool, setup: Callable[[], None], undo: Callable[[], None]
) -> list[object]:
    cfg = base_config()
    backend = compose.sim_backend(cfg)
    ctrl = compose.controller(cfg)
    m, cmd = Measurement(), CoilCommand()
    pauses = _Pauses()
    durations = np.empty(ticks)
    clock = time.perf_counter_ns
    with backend:
        backend.read(m)
        ctrl.reset(m)
        for f in range(3):
            ctrl.set_target_deg(f, 20.0, 60.0 + 120.0 * f)
        setup()
        tracked0 = len(gc.get_objects())
        kept: list[list[float]] = []
        gc.callbacks.append(pauses.callback)
        try:
            for i in range(ticks):
                t0 = clock()
                backend.read(m)
                ctrl.step(m, cmd)
                backend.write(cmd)
                if keep:
                    kept.append(list(m.lvdt_m))
                durations[i] = clock() - t0
            t0 = clock()
            gc.collect()
            full_us = (clock() - t0) / 1e3
        finally:
            gc.callbacks.remove(pauses.callback)
            growth = len(gc.get_objects()) - tracked0 - len(kept)
            undo()
    row: list[object] = []
    for gen in (0, 1, 2):
        p = pauses.by_gen[gen]
        row += [len(p) * 1e5 / ticks, max(p) if p else None]
    row += [
        float(np.percentile(durations, 99.9)) / 1e3,
        float(durations.max()) / 1e3,
        full_us,
        growth,
    ]
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=100_000)
    ap.add_argument("--heap", type=int, default=200_000, help="extra long-lived containers")
    ap.add_argument(
        "--no-keep", action="store_true", help="do not keep one list per tick (a trace row)"
    )
    args = ap.parse_args()
    ballast = [{"k": [i]} for i in range(args.heap)]  # long-lived start-up objects
    rows = []
    for name, (setup, undo) in _strategies().items():
        rows.append([name, *run(args.ticks, not args.no_keep, setup, undo)])
    print(
        f"gc pauses in the tick, {args.ticks} ticks, {len(gc.get_objects())} tracked objects "
        f"at start-up ({machine_line()})\n"
    )
    header = (
        "strategy",
        "gen0 /1e5 ticks",
        "gen0 max [us]",
        "gen1 /1e5",
        "gen1 max [us]",
        "gen2 /1e5",
        "gen2 max [us]",
        "tick p99.9 [us]",
        "tick max [us]",
        "gc.collect() [us]",
        "garbage left",
    )
    print(table(header, rows))
    del ballast


if __name__ == "__main__":
    main()
