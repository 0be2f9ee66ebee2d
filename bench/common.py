"""Helpers shared by the benchmarks: config variants, markdown tables, report sections."""

from __future__ import annotations

import gc
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gripperd.config.overrides import with_keys
from gripperd.loop.latency import machine_info
from gripperd.loop.latency import machine_line as _machine_line
from gripperd.schema import GripperdConfig, load_config
from gripperd.sweep.summary import spread_text
from hal.hot_path import HOT_PATH, PURE_ENV

ROOT = Path(__file__).resolve().parent.parent
BENCH = Path(__file__).resolve().parent


def base_config() -> GripperdConfig:
    return load_config(ROOT / "config" / "sim.yaml")


def variant(cfg: GripperdConfig, **sections: dict[str, Any]) -> GripperdConfig:
    """``cfg`` with some keys replaced (see ``gripperd.config.overrides.with_keys``)."""
    return with_keys(cfg, **sections)


def fmt(v: object) -> str:
    """A table cell: None as '-', floats to 3 significant digits (whole above 1000)."""
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def machine_line() -> str:
    """CPU model, cores, kernel, Python, date and load average, in one line."""
    return _machine_line(machine_info())


def percentiles_us(
    values: NDArray[Any] | Sequence[float], to_us: float = 1e-3
) -> tuple[float, float]:
    """p50 and p99 [us] of durations; ``to_us`` converts their unit (1e-3: nanoseconds)."""
    us = np.asarray(values, dtype=np.float64) * to_us
    return float(np.percentile(us, 50)), float(np.percentile(us, 99))


def time_calls(fn: Callable[..., object], calls: int, *args: object) -> tuple[float, float]:
    """p50 and p99 [us] of ``fn(k, *args)`` for ``k`` in ``range(calls)``, timed one by one
    with the garbage collector off, after a warm-up of the first 1000."""
    durations = np.empty(calls)
    clock = time.perf_counter_ns
    for k in range(min(calls, 1000)):
        fn(k, *args)
    gc.disable()
    try:
        for k in range(calls):
            t0 = clock()
            fn(k, *args)
            durations[k] = clock() - t0
    finally:
        gc.enable()
    return percentiles_us(durations)


def spread(values: Sequence[float | None], digits: int = 3) -> str:
    """``mean (min-max)`` of the values that exist; the mean alone if they all print alike
    (``gripperd sweep``'s cells, with fewer digits)."""
    return spread_text(values, digits)


@dataclass
class Section:
    """One part of the report: a markdown body (after its '## title'), data and plots."""

    key: str
    title: str
    body: str
    data: dict[str, Any] = field(default_factory=dict)
    plots: list[str] = field(default_factory=list)  # file names next to the report
    seconds: float = 0.0
    skipped: str | None = None  # why it did not run, if it did not


class Stopwatch:
    """Wall time since construction [s]."""

    def __init__(self) -> None:
        self._t0 = time.perf_counter()

    @property
    def seconds(self) -> float:
        return time.perf_counter() - self._t0


_CALL = (
    "import importlib, json, sys\n"
    "f = getattr(importlib.import_module(sys.argv[1]), sys.argv[2])\n"
    "print(json.dumps(f(*json.loads(sys.argv[3]))))\n"
)


def interpreted(module: str, function: str, *args: Any, timeout_s: float = 1800.0) -> Any:
    """``module.function(*args)`` in a fresh process with ``GRIPPERD_PURE=1``: the same
    figure from the interpreted hot path, beside the compiled one (docs/hot-path.md).

    None when this process already runs interpreted (the figure beside is that one).
    Arguments and the result travel as JSON.
    """
    if not HOT_PATH.compiled:
        return None
    r = subprocess.run(
        [sys.executable, "-c", _CALL, module, function, json.dumps(args)],
        cwd=Path(__file__).resolve().parent.parent,
        env={**os.environ, PURE_ENV: "1"},
        capture_output=True,
        text=True,
        timeout=timeout_s,
        check=True,
    )
    return json.loads(r.stdout.splitlines()[-1])


def ratio(compiled: float | None, pure: float | None) -> str:
    """``pure / compiled`` as ``"9.1x"``; ``-`` where either is missing."""
    if compiled is None or pure is None or compiled <= 0:
        return "-"
    return f"{pure / compiled:.1f}x"
