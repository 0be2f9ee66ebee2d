"""One run of a sweep, in a worker process (local or on a Dask cluster): the figures.

``run_one`` is what the workers execute: it simulates the scenario on the configuration
(``gripperd.compose.run_scenario``, exactly what ``gripperd simulate`` runs) and returns
the figures of ``summary.json`` flattened to one row (``FIGURES``), or the error that
stopped it.  It never raises: a failed run is a row, not a lost sweep.  docs/sweep.md.
"""

from __future__ import annotations

import dataclasses
import signal
import traceback
from typing import Any, Final

from gripperd.batch.metrics import FingerSummary, summarize
from gripperd.compose import run_scenario
from gripperd.scenario.format import Scenario
from gripperd.schema import GripperdConfig

FINGER_FIGURES: Final = tuple(f.name for f in dataclasses.fields(FingerSummary))
"""The per-finger figures of ``summary.json``."""
FINGERS: Final = 3

#: Over the fingers: how each per-finger figure becomes one of the run (the slowest
#: finger's settling, the mean RMS error, the worst peak, ...); None if a finger has none.
HAND_FIGURES: Final = {
    "settling_time_s": "max",
    "rms_error_deg": "mean",
    "max_error_deg": "max",
    "tracking_rms_deg": "mean",
    "tracking_max_deg": "max",
    "switching_rate_hz": "mean",
    "coil_on_fraction": "mean",
}
RUN_FIGURES: Final = ("duration_s", "ticks", "realtime_factor", "wall_s")
"""Figures of the whole run (``summary.json``'s top level)."""
FIGURES: Final = (
    *RUN_FIGURES,
    *HAND_FIGURES,
    *(f"f{f}_{name}" for f in range(FINGERS) for name in FINGER_FIGURES),
)
"""Every figure column of ``results.csv``, in order."""


def _over_fingers(values: list[Any], how: str) -> float | None:
    if any(v is None for v in values):
        return None
    return float(max(values)) if how == "max" else float(sum(values) / len(values))


def figures(summary: dict[str, Any]) -> dict[str, Any]:
    """The row of a ``summarize`` result: run, hand and per-finger figures, and the fault."""
    fingers: dict[str, dict[str, Any]] = summary["fingers"]
    row: dict[str, Any] = {name: summary[name] for name in RUN_FIGURES}
    for name, how in HAND_FIGURES.items():
        row[name] = _over_fingers([fingers[str(f)][name] for f in range(FINGERS)], how)
    for f in range(FINGERS):
        for name in FINGER_FIGURES:
            row[f"f{f}_{name}"] = fingers[str(f)][name]
    fault = summary["fault"]
    row["fault"] = "" if fault is None else f"{fault['code']} at t = {fault['t_s']:.4f} s"
    return row


def run_one(config: GripperdConfig, scenario: Scenario) -> dict[str, Any]:
    """The figures of one run, or ``{"error": text}``; never raises."""
    try:
        return figures(summarize(run_scenario(config, scenario)))
    except Exception as exc:  # a run that fails is a row with its error
        where = traceback.extract_tb(exc.__traceback__)[-1]
        return {"error": f"{type(exc).__name__}: {exc} ({where.filename}:{where.lineno})"}


def ignore_interrupts() -> None:
    """A local worker's start: Ctrl-C is the parent's to handle (it stops the sweep and
    lets the runs in flight end), so a worker neither dies of it nor prints a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
