"""A sweep: runs of one scenario over grid points and seeds, on a pool, into ``DIR``.

``prepare`` loads each grid point's configuration once (the file, its ``--set`` and the
point's values, validated as ``gripperd simulate`` would; a point that does not load is
a row with the error for each of its seeds, not a lost sweep).  ``open_results`` takes
the output directory (its lock, the sweep's identity, the rows there are); ``execute``
sends the runs not yet in ``results.csv`` to the pool and appends each row as it ends;
Ctrl-C stops it with what ended kept; the same sweep again resumes.  docs/sweep.md.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gripperd import __version__
from gripperd.config.overrides import with_keys
from gripperd.config.settings import Setting
from gripperd.errors import GripperdError
from gripperd.scenario.format import Scenario
from gripperd.schema import GripperdConfig, load_config
from gripperd.sweep import interrupts
from gripperd.sweep.grid import SEED_KEY, Run, point_settings
from gripperd.sweep.pools import Pool, Task
from gripperd.sweep.results import STATUS_ERROR, ResultsFile, check_identity


@dataclass(frozen=True)
class SweepSpec:
    """What is swept: the configuration file and its settings, the scenario, the runs."""

    config_path: str
    settings: tuple[Setting, ...]
    scenario_path: str
    scenario: Scenario
    keys: tuple[str, ...]
    runs: tuple[Run, ...]

    def identity(self) -> dict[str, Any]:
        """What makes two sweeps the same (``sweep.json``): the configuration file's
        contents and settings, the scenario's contents, the swept keys and gripperd's
        version (not the grid's values or the seeds: a sweep may grow; the paths are
        kept for people, not compared)."""
        try:
            text = Path(self.config_path).read_bytes()
        except OSError as exc:
            raise GripperdError(f"{self.config_path}: cannot read: {exc.strerror}") from None
        return {
            "config": self.config_path,
            "config_sha256": hashlib.sha256(text).hexdigest(),
            "settings": [f"{s.key}={s.text}" for s in self.settings],
            "scenario": self.scenario_path,
            "scenario_sha256": hashlib.sha256(repr(self.scenario).encode()).hexdigest(),
            "keys": list(self.keys),
            "gripperd": __version__,
        }


@dataclass
class Prepared:
    """Each grid point's configuration, or the problem that stopped it loading."""

    configs: dict[tuple[str, ...], GripperdConfig] = field(default_factory=dict)
    problems: dict[tuple[str, ...], str] = field(default_factory=dict)


def prepare(spec: SweepSpec, on_point: Callable[[int, int], None] | None = None) -> Prepared:
    """Load every grid point (``on_point(done, total)`` after each)."""
    out = Prepared()
    point_list = list(dict.fromkeys(run.point for run in spec.runs))
    seeds = [run.seed for run in spec.runs]
    for i, point in enumerate(point_list):
        settings = [*spec.settings, *point_settings(spec.keys, point)]
        # The highest seed too: then every seed of the sweep is within hal.sim.seed's bounds.
        settings.append(Setting(SEED_KEY, str(max(seeds, default=0)), "--seeds"))
        try:
            out.configs[point] = load_config(spec.config_path, settings)
        except GripperdError as exc:
            out.problems[point] = " ".join(str(exc).split())
        if on_point is not None:
            on_point(i + 1, len(point_list))
    return out


def config_for(prepared: Prepared, run: Run) -> GripperdConfig:
    """The configuration of one run: its grid point's, with its seed."""
    return with_keys(prepared.configs[run.point], hal={"sim": {"seed": run.seed}})


@dataclass
class Outcome:
    """How ``execute`` ended."""

    done_before: int  # runs found in results.csv, not run again
    ran: int = 0  # runs that ended now
    interrupted: bool = False  # Ctrl-C
    stopped: str = ""  # why the pool stopped before the end (the scheduler was lost)


def open_results(spec: SweepSpec, out: Path) -> ResultsFile:
    """``out``'s results of this sweep, locked for this process (another sweep in the
    directory, or this one running twice, is refused), its failed runs dropped to run
    again."""
    results = ResultsFile(out, spec.keys)
    results.lock()
    check_identity(out, spec.identity())
    results.load()
    wanted = set(spec.runs)
    keep = [
        run
        for run in results.rows
        if run not in wanted or results.rows[run]["status"] != STATUS_ERROR
    ]
    results.start(keep)
    return results


def execute(
    spec: SweepSpec,
    prepared: Prepared,
    results: ResultsFile,
    pool: Pool,
    on_row: Callable[[int, int], None] | None = None,
    on_interrupt: Callable[[int], None] | None = None,
) -> Outcome:
    """Run what ``results`` lacks on ``pool``, appending each row as it ends.

    ``on_row(done, total)`` after each row.  Ctrl-C (``KeyboardInterrupt``): no run
    starts any more, ``on_interrupt(in_flight)``, and the rows of the runs in flight are
    kept as they end; a second Ctrl-C stops those at once.  Returns with ``interrupted``
    set then, or ``stopped`` if the pool failed (the rows so far are kept either way).
    """
    todo = [run for run in spec.runs if run not in results.rows]
    outcome = Outcome(done_before=len(spec.runs) - len(todo))
    for run in todo:  # a grid point that does not load: a row per seed, run by no one
        problem = prepared.problems.get(run.point)
        if problem is not None:
            results.append(run, {"error": f"configuration: {problem}"})
            outcome.ran += 1
        elif run.point not in prepared.configs:
            raise ValueError(f"grid point {run.point} was not prepared")
    tasks: list[Task] = [
        (i, config_for(prepared, run), spec.scenario)
        for i, run in enumerate(todo)
        if run.point in prepared.configs
    ]
    total = len(spec.runs)

    def add(tag: int, row: dict[str, Any]) -> None:  # the pools call it with Ctrl-C held
        results.append(todo[tag], row)
        outcome.ran += 1
        if on_row is not None:
            on_row(outcome.done_before + outcome.ran, total)

    if on_row is not None:
        on_row(outcome.done_before + outcome.ran, total)
    try:
        pool.run(tasks, add)
    except GripperdError as exc:  # the pool cannot go on (a lost scheduler)
        outcome.stopped = str(exc)
    except KeyboardInterrupt:
        outcome.interrupted = True
        try:
            with interrupts.deferred():  # a second Ctrl-C right away: after this
                in_flight = pool.cancel()
                if on_interrupt is not None:
                    on_interrupt(in_flight)
            pool.drain(add)
        except KeyboardInterrupt:
            pool.terminate()
    return outcome
