"""``gripperd sweep``: one scenario over a grid of configuration values and seeds.

The runs are ``gripperd simulate``'s (``gripperd.sweep``), on local worker processes or a
Dask distributed cluster (``--scheduler``).  A progress bar on a terminal, nothing
while it runs otherwise; at the end ``DIR/results.csv``, ``DIR/summary.md`` and the plots.
docs/sweep.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

from gripperd.commands.config_options import add_config_options, load_from_args
from gripperd.errors import EXIT_FAILURE, EXIT_OK, GripperdError
from gripperd.plot import PlotUnavailableError
from gripperd.progress import Progress, isatty
from gripperd.scenario.format import load_scenario
from gripperd.sweep.grid import (
    Axis,
    Run,
    SweepUsageError,
    check_axes,
    parse_axis,
    parse_seeds,
    point_text,
    product,
)
from gripperd.sweep.pools import MAX_JOBS, DaskPool, LocalPool, Pool
from gripperd.sweep.results import (
    RESULTS,
    STATUS_ERROR,
    STATUS_FAULT,
    STATUS_OK,
    STATUSES,
    columns,
)
from gripperd.sweep.summary import (
    DEFAULT_RANK,
    SUMMARY,
    plot_key,
    plot_name,
    summary_text,
    write_summary,
)
from gripperd.sweep.sweep import SweepSpec, execute, open_results, prepare
from gripperd.sweep.task import HAND_FIGURES

EXIT_INTERRUPTED = 130


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _jobs(text: str) -> int:
    try:
        jobs = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of processes") from None
    if not 1 <= jobs <= MAX_JOBS:
        raise argparse.ArgumentTypeError(f"{jobs}: 1..{MAX_JOBS} worker processes")
    return jobs


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a scenario over a grid of configuration values and seeds",
        description="Simulate SCENARIO for every combination of the --grid values and every "
        "seed (hal.sim.seed: the coil gains and the LVDT noise it draws), as gripperd "
        "simulate would, on local worker processes or a Dask cluster.  Writes "
        "DIR/results.csv (a row per run: the swept values, the seed, every figure), "
        "DIR/summary.md (each grid point over its seeds, best first) and a plot per swept "
        "key.  A run that fails is a row with its error; Ctrl-C keeps the runs that ended, "
        "and the same command again runs only what is missing.",
        epilog="Example: gripperd sweep --config config/sim.yaml --scenario "
        "config/scenarios/step.yaml --grid control.c_per_s=40,60,80 "
        "--grid control.integral_gain_per_s2=0,400 --seeds 1-20 --jobs 2 --out out/sweep",
    )
    add_config_options(p)
    p.add_argument("--scenario", required=True, help="YAML scenario file")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a configuration key and its values (YAML, as --set takes them); repeatable: "
        "the runs are every combination",
    )
    p.add_argument(
        "--seeds",
        default=None,
        help="seeds to run each grid point with: 1-20, 1,3,5 or 1-3,10 "
        "(default: the configuration's hal.sim.seed)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (resumed)")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--jobs",
        type=_jobs,
        default=_usable_cpus(),
        help="local worker processes (default: the usable CPUs, %(default)s here)",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on the Dask distributed scheduler at ADDRESS (tcp://host:8786; "
        "needs the cluster extra, and gripperd on the workers)",
    )
    p.add_argument(
        "--rank",
        choices=list(HAND_FIGURES),
        default=DEFAULT_RANK,
        help="the figure that orders summary.md, lowest first (default %(default)s)",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write the plots")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(handler=handle)


def _spec(args: argparse.Namespace) -> tuple[SweepSpec, list[Axis], tuple[int, ...]]:
    """The sweep of the command line (usage and configuration errors raised here)."""
    axes = [parse_axis(g) for g in args.grid]
    check_axes(axes, args.settings)
    keys = tuple(a.key for a in axes)
    columns(keys)  # a key that clashes with a column: refused before any work
    base = load_from_args(args)
    seeds = parse_seeds(args.seeds) if args.seeds is not None else (base.hal.sim.seed,)
    scenario = load_scenario(args.scenario)
    spec = SweepSpec(
        str(args.config),
        tuple(args.settings),
        str(args.scenario),
        scenario,
        keys,
        tuple(product(axes, seeds)),
    )
    return spec, axes, seeds


def _outputs(
    args: argparse.Namespace,
    spec: SweepSpec,
    axes: list[Axis],
    seeds: tuple[int, ...],
    rows: dict[Run, dict[str, Any]],
    pool: Pool,
) -> list[str]:
    """Write summary.md and the plots; the names of the files written."""
    out = Path(args.out)
    notes = [
        f"`gripperd sweep` of `{spec.scenario_path}` on `{spec.config_path}`"
        + "".join(f" `--set {s.key}={s.text}`" for s in spec.settings)
        + f"; grid {', '.join(f'{a.key} = {list(a.values)}' for a in axes) or 'none'}; "
        f"seeds {_seeds_text(seeds)}; on {pool.where} ({pool.workers})."
    ]
    summary = summary_text(
        f"Sweep of {spec.scenario_path}", spec.keys, spec.runs, rows, args.rank, notes
    )
    _written(out / SUMMARY, lambda path: write_summary(path, summary))
    written = [RESULTS, SUMMARY]
    if args.no_plot or not rows:
        return written
    try:
        for i, axis in enumerate(axes):
            draw = partial(
                plot_key, keys=spec.keys, axis=i, values=axis.values, runs=spec.runs, rows=rows
            )
            _written(out / plot_name(axis.key), draw)
            written.append(plot_name(axis.key))
    except PlotUnavailableError as exc:
        print(f"plots skipped: {exc}", file=sys.stderr)
    return written


def handle(args: argparse.Namespace) -> int:
    t0 = time.monotonic()
    spec, axes, seeds = _spec(args)
    keys = spec.keys
    show = not args.quiet and isatty(sys.stderr)
    loading = Progress("sweep: loading grid points", 1, enabled=show, unit="points")
    try:
        prepared = prepare(spec, lambda done, total: _count(loading, done, total))
    finally:
        loading.close()
    for point, problem in prepared.problems.items():
        print(f"sweep: grid point {point_text(keys, point)}: {problem}", file=sys.stderr)
    if not prepared.configs:
        raise SweepUsageError("sweep: no grid point has a configuration that loads (above)")
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GripperdError(f"{out}: cannot create output directory: {exc.strerror}") from None
    results = open_results(spec, out)
    pool: Pool = DaskPool(args.scheduler) if args.scheduler else LocalPool(args.jobs)
    progress = Progress("sweep", len(spec.runs), enabled=show, unit="runs")

    def interrupted(in_flight: int) -> None:
        progress.close()
        if in_flight:
            print(
                f"sweep: stopping: waiting for the {in_flight} run(s) in flight "
                "(Ctrl-C again to drop them)",
                file=sys.stderr,
                flush=True,
            )

    with pool:
        progress.restart(len(results.rows.keys() & set(spec.runs)))
        try:
            outcome = execute(
                spec,
                prepared,
                results,
                pool,
                on_row=lambda done, _total: progress.update(done),
                on_interrupt=interrupted,
            )
        finally:
            progress.close()
    rows = {run: results.rows[run] for run in spec.runs if run in results.rows}
    tally = {s: sum(1 for r in rows.values() if r["status"] == s) for s in STATUSES}
    written = _outputs(args, spec, axes, seeds, rows, pool)
    done = len(rows)
    print(
        f"sweep: {done} of {len(spec.runs)} runs ({tally[STATUS_OK]} ok, "
        f"{tally[STATUS_FAULT]} faulted, {tally[STATUS_ERROR]} failed; "
        f"{outcome.done_before} from an earlier run of this sweep) in "
        f"{time.monotonic() - t0:.1f} s on {pool.where}; wrote {', '.join(written)} to {out}"
    )
    left = len(spec.runs) - done
    if outcome.interrupted:
        print(
            f"sweep: interrupted with {done} of {len(spec.runs)} runs done, kept in "
            f"{out / RESULTS}; the same command again runs the other {left}",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if outcome.stopped or left:
        print(
            f"sweep: {outcome.stopped or 'the pool stopped'}: {left} of {len(spec.runs)} "
            "runs not done",
            file=sys.stderr,
        )
        return EXIT_FAILURE
    return EXIT_FAILURE if tally[STATUS_ERROR] else EXIT_OK


def _written(path: Path, write: Callable[[Path], None]) -> None:
    """``write(path)``, a failure to write said of the path."""
    try:
        write(path)
    except OSError as exc:
        raise GripperdError(f"{path}: cannot write: {exc.strerror or exc}") from None


def _count(progress: Progress, done: int, total: int) -> None:
    progress.total_s = total
    progress.update(done)


def _seeds_text(seeds: tuple[int, ...]) -> str:
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[-1] + 1)):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(str(s) for s in seeds)
