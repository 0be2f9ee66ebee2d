"""``DIR/summary.md`` and the plots: each grid point's figures over its seeds, best first.

Per grid point and figure of the hand (``gripperd.sweep.task.HAND_FIGURES``): the mean
over the runs that gave it, and (min-max) where they differ.  Points are ranked by the
mean of one figure (``--rank``, default the steady RMS error; lower is better); a point
where a run failed, faulted or left a figure empty (a finger that never settled) comes
after every complete one.  docs/sweep.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from gripperd.fileio import atomic_write, umask_mode
from gripperd.plot import png, pyplot
from gripperd.sweep.grid import Run, point_text
from gripperd.sweep.results import STATUS_ERROR, STATUS_FAULT, STATUS_OK
from gripperd.sweep.task import HAND_FIGURES

SUMMARY: Final = "summary.md"
DEFAULT_RANK: Final = "rms_error_deg"
PLOTTED: Final = (
    "settling_time_s",
    "rms_error_deg",
    "max_error_deg",
    "tracking_rms_deg",
    "switching_rate_hz",
    "coil_on_fraction",
)
"""The figures drawn against each swept key."""


DIGITS: Final = 4
"""Significant digits of the numbers of ``summary.md``."""


def number_text(value: float, digits: int = DIGITS) -> str:
    """``value`` to ``digits`` significant digits (what ``summary.md`` prints)."""
    return f"{value:.{digits}g}"


def spread_text(values: Sequence[float | None], digits: int = DIGITS) -> str:
    """``mean (min-max)`` of the values that are numbers; the mean alone where they all
    print alike; ``-`` if there are none."""
    vals = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not vals:
        return "-"
    mean, lo, hi = (number_text(x, digits) for x in (sum(vals) / len(vals), min(vals), max(vals)))
    return mean if lo == hi else f"{mean} ({lo}-{hi})"


@dataclass
class Point:
    """One grid point's runs: their outcomes and figures."""

    point: tuple[str, ...]
    runs: int = 0
    counts: dict[str, int] = field(
        default_factory=lambda: dict.fromkeys((STATUS_OK, STATUS_FAULT, STATUS_ERROR), 0)
    )
    values: dict[str, list[float | None]] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)

    def mean(self, name: str) -> float | None:
        vals = [v for v in self.values.get(name, []) if v is not None]
        return sum(vals) / len(vals) if vals else None

    @property
    def complete(self) -> bool:
        """Every run ended without a fault or an error and gave every figure."""
        return self.counts[STATUS_OK] == self.runs and all(
            v is not None for vals in self.values.values() for v in vals
        )

    def cell(self, name: str) -> str:
        """``summary.md``'s cell: the spread over the runs, and how many gave none."""
        values = self.values.get(name, [])
        missing = sum(1 for v in values if v is None)
        text = spread_text(values)
        return text + (f" [{missing} none]" if missing and text != "-" else "")


def points(runs: Sequence[Run], rows: dict[Run, dict[str, Any]]) -> list[Point]:
    """The grid points of ``runs`` (in their order) with the rows there are for them."""
    by_point: dict[tuple[str, ...], Point] = {}
    for run in runs:
        p = by_point.setdefault(run.point, Point(run.point))
        row = rows.get(run)
        if row is None:
            continue
        p.runs += 1
        p.counts[row["status"]] += 1
        if row["status"] == STATUS_ERROR:
            p.errors.append(f"seed {run.seed}: {row['error']}")
            continue
        for name in HAND_FIGURES:
            p.values.setdefault(name, []).append(row.get(name))
    return list(by_point.values())


def ranked(pts: Sequence[Point], rank: str) -> list[Point]:
    """Complete points by ``rank``'s mean (lowest first), then the others, likewise."""

    def key(p: Point) -> tuple[int, float]:
        m = p.mean(rank)
        return (0 if p.complete and p.runs else 1, math.inf if m is None else m)

    return sorted(pts, key=key)


def summary_text(
    title: str,
    keys: Sequence[str],
    runs: Sequence[Run],
    rows: dict[Run, dict[str, Any]],
    rank: str,
    notes: Sequence[str] = (),
) -> str:
    """The markdown of ``summary.md``."""
    pts = ranked(points(runs, rows), rank)
    done = sum(p.runs for p in pts)
    tally = {s: sum(p.counts[s] for p in pts) for s in (STATUS_OK, STATUS_FAULT, STATUS_ERROR)}
    lines = [
        f"# {title}",
        "",
        f"{done} of {len(runs)} runs done: {tally[STATUS_OK]} ok, {tally[STATUS_FAULT]} "
        f"faulted (the supervisor latched a fault: coils off to the end), "
        f"{tally[STATUS_ERROR]} failed.",
        *notes,
        "",
        f"Grid points best first by the mean of `{rank}` over the seeds (lower is better); "
        "a point with a failed or faulted run, or a figure left empty (a finger that never "
        "settled), comes after the complete ones. Each cell: the mean over the runs that "
        "gave the figure, (min-max) where they differ, [n none] for the runs that gave "
        "none. Every run is a row of `results.csv`.",
        "",
    ]
    header = ["rank", *keys, "runs ok/fault/error", *HAND_FIGURES]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for i, p in enumerate(pts, start=1):
        c = p.counts
        cells = [
            str(i),
            *p.point,
            f"{c[STATUS_OK]}/{c[STATUS_FAULT]}/{c[STATUS_ERROR]}",
            *(p.cell(name) for name in HAND_FIGURES),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    failed = [(p, e) for p in pts for e in p.errors]
    if failed:
        lines += ["", "## Failed runs", ""]
        lines += [f"- {point_text(keys, p.point)}, {e}" for p, e in failed]
    return "\n".join(lines) + "\n"


def write_summary(path: Path, text: str) -> None:
    atomic_write(path, text.encode(), mode=umask_mode())


def _position(values: Sequence[str]) -> tuple[list[float], list[str] | None]:
    """x positions of a key's values: the numbers themselves, else 0, 1, 2 (with labels)."""
    try:
        return [float(v) for v in values], None
    except ValueError:
        return [float(i) for i in range(len(values))], list(values)


def plot_key(
    path: Path,
    keys: Sequence[str],
    axis: int,
    values: Sequence[str],
    runs: Sequence[Run],
    rows: dict[Run, dict[str, Any]],
) -> None:
    """Each figure of ``PLOTTED`` against swept key ``keys[axis]``: every run that gave it
    (dots) and the mean over the runs at each value (line).  Needs matplotlib."""
    plt = pyplot()
    xs, labels = _position(values)
    x_of = dict(zip(values, xs, strict=True))
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), constrained_layout=True)
    for ax, name in zip(axes.ravel(), PLOTTED, strict=True):
        dots_x: list[float] = []
        dots_y: list[float] = []
        sums: dict[float, list[float]] = {}
        for run in runs:
            row = rows.get(run)
            v = None if row is None else row.get(name)
            if v is None or row is None or row["status"] == STATUS_ERROR:
                continue
            x = x_of[run.point[axis]]
            dots_x.append(x)
            dots_y.append(float(v))
            sums.setdefault(x, []).append(float(v))
        ax.plot(dots_x, dots_y, ".", alpha=0.35, color="tab:blue")
        mx = sorted(sums)
        ax.plot(mx, [sum(sums[x]) / len(sums[x]) for x in mx], "-o", color="tab:red", ms=3)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(keys[axis], fontsize=8)
        if labels is not None:
            ax.set_xticks(xs, labels, fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(f"every run against {keys[axis]} (red: mean at each value)", fontsize=10)
    atomic_write(path, png(fig, 80), mode=umask_mode())


def plot_name(key: str) -> str:
    return f"plot_{key}.png"
