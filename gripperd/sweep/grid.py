"""The runs of a sweep: ``--grid KEY=V1,V2,...`` axes, ``--seeds 1-20`` and their product.

A grid value is the YAML text of a ``--set`` (``gripperd.config.settings``): it is
checked exactly as the file's value would be, when the sweep loads each grid point.  A
run is one grid point (one value per axis, in the axes' order) and one seed
(``hal.sim.seed``: the coil gains and the LVDT noise it draws).  docs/sweep.md.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

from gripperd.config.settings import MAX_SETTINGS, Setting, parse_setting
from gripperd.errors import EXIT_USAGE, GripperdError

SEED_KEY: Final = "hal.sim.seed"
"""The key a sweep's seed sets."""
MAX_SEED: Final = 2**32 - 1
"""The largest seed (``hal.sim.seed``'s bound)."""
MAX_AXES: Final = 10
"""Most ``--grid`` axes of one sweep."""
MAX_RUNS: Final = 100_000
"""Most runs of one sweep (grid points times seeds)."""
MAX_VALUES: Final = 1000
"""Most values of one axis, and most seeds."""


class SweepUsageError(GripperdError):
    """A ``--grid`` or ``--seeds`` that cannot be swept (exit status 2, a usage error)."""

    exit_code: int = EXIT_USAGE


@dataclass(frozen=True, slots=True)
class Axis:
    """One ``--grid``: a configuration ``key`` and the YAML texts of its ``values``."""

    key: str
    values: tuple[str, ...]


@dataclass(frozen=True, slots=True, order=True)
class Run:
    """One simulation of a sweep: a grid ``point`` (one value per axis) and a ``seed``."""

    point: tuple[str, ...]
    seed: int


def parse_axis(argument: str) -> Axis:
    """``KEY=V1,V2,...`` as an ``Axis``, or ``SweepUsageError`` naming the option."""
    key, sep, text = argument.partition("=")
    where = f"--grid {argument[:80]}"
    if not sep or not text.strip():
        raise SweepUsageError(f"{where}: expected KEY=V1,V2,..., e.g. control.c_per_s=40,60,80")
    values = tuple(v.strip() for v in text.split(","))
    if any(not v for v in values):
        raise SweepUsageError(f"{where}: an empty value (two commas, or one at an end)")
    if len(values) > MAX_VALUES:
        raise SweepUsageError(f"{where}: at most {MAX_VALUES} values, got {len(values)}")
    if len(set(values)) != len(values):
        raise SweepUsageError(f"{where}: a value given twice")
    for value in values:
        try:
            parse_setting(f"{key.strip()}={value}")
        except GripperdError as exc:
            raise SweepUsageError(f"{where}: {exc}") from None
    key = key.strip()
    if key == SEED_KEY:
        raise SweepUsageError(f"{where}: the seeds are swept with --seeds, not --grid")
    return Axis(key, values)


def parse_seeds(argument: str) -> tuple[int, ...]:
    """``1-20``, ``1,3,5`` or ``1-3,10`` as seeds in the order given, each once."""
    seeds: list[int] = []
    where = f"--seeds {argument[:80]}"
    for part in argument.split(","):
        lo_text, dash, hi_text = part.strip().partition("-")
        try:
            lo = int(lo_text)
            hi = int(hi_text) if dash else lo
        except ValueError:
            raise SweepUsageError(
                f"{where}: {part.strip()!r} is not a seed or a range such as 1-20"
            ) from None
        if not 0 <= lo <= hi <= MAX_SEED:
            raise SweepUsageError(
                f"{where}: {part.strip()!r}: seeds are 0..{MAX_SEED}, a range low-high"
            )
        if hi - lo + 1 + len(seeds) > MAX_VALUES:
            raise SweepUsageError(f"{where}: at most {MAX_VALUES} seeds")
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return tuple(seeds)


def check_axes(axes: Sequence[Axis], settings: Sequence[Setting]) -> None:
    """No axis twice, none beyond ``MAX_AXES``, room for the ``--set`` beside them."""
    keys = [a.key for a in axes]
    if len(keys) > MAX_AXES:
        raise SweepUsageError(f"--grid: at most {MAX_AXES} axes, got {len(keys)}")
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise SweepUsageError(f"--grid {twice[0]}: the same key in two --grid options")
    if len(settings) + len(keys) + 1 > MAX_SETTINGS:
        raise SweepUsageError(f"--set and --grid: at most {MAX_SETTINGS - 1} keys together")


def product(axes: Sequence[Axis], seeds: Sequence[int]) -> list[Run]:
    """Every grid point with every seed: the first axis slowest, the seed fastest."""
    count = math.prod(len(a.values) for a in axes) * len(seeds)
    if count > MAX_RUNS:  # counted before any is made: 1000^3 points would not fit
        raise SweepUsageError(f"--grid x --seeds: {count} runs, at most {MAX_RUNS}")
    points = itertools.product(*(a.values for a in axes))
    return [Run(tuple(p), s) for p in points for s in seeds]


def point_settings(keys: Sequence[str], point: Sequence[str]) -> list[Setting]:
    """The ``--set`` of a grid point (its values are YAML, as on the command line)."""
    return [Setting(k, v, "--grid") for k, v in zip(keys, point, strict=True)]


def point_text(keys: Sequence[str], point: Sequence[str]) -> str:
    """``control.c_per_s=40, estimator.kind=sosm``: a grid point for people."""
    return ", ".join(f"{k}={v}" for k, v in zip(keys, point, strict=True)) or "(no grid)"
