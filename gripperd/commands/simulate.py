"""``gripperd simulate``: a scenario on the simulated gripper, as fast as the machine allows.

``gripperd.compose.run_scenario`` wires the configuration's components into the batch
run (``gripperd.batch.simulation``: the daemon's tick and supervisor on the simulated clock).
Progress goes to stderr while it runs (``gripperd.progress``; ``--quiet`` turns it off).
The last lines say what each time figure is: the simulated time, the loop's wall time
(the simulation proper, the realtime factor's denominator) and the whole command's wall
time with its parts (loading, loop, trace, plot).  ``summary.json`` has them too
(docs/scenario-format.md).  ``--record FILE.csv`` also writes what ``gripperctl record``
writes (the daemon's recorder), for ``gripperd identify``.  A supervisor trip is printed
once and exits with status 1, after the trace, summary and plot are written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from gripperd.batch.metrics import summarize
from gripperd.batch.output import trace_columns, write_summary, write_trace
from gripperd.commands.config_options import add_config_options, load_from_args, settings_text
from gripperd.compose import run_scenario, scenario_ticks
from gripperd.daemon.recorder import RecordBuffer, write_csv
from gripperd.errors import GripperdError
from gripperd.fileio import atomic_open
from gripperd.plot import PlotUnavailableError, plot_trace
from gripperd.progress import Progress
from gripperd.scenario.format import load_scenario

#: Exit status of a run whose supervisor latched a fault ("failed while running").
EXIT_FAULT = 1


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="run a scenario on the simulated gripper (batch, faster than real time)",
        description="Simulate SCENARIO with the controller of CONFIG on the simulated gripper "
        "and write DIR/trace.csv, DIR/summary.json and (with the plot extra) DIR/plot.png.  "
        "The daemon's safety supervisor watches the run: a fault it latches holds every "
        "coil off to the end, is printed, and makes the exit status 1.  "
        "Progress on stderr while it runs.",
        epilog="Example: gripperd simulate --config config/sim.yaml "
        "--scenario config/scenarios/step.yaml --out out/step",
    )
    add_config_options(p)
    p.add_argument("--scenario", required=True, help="YAML scenario file")
    p.add_argument("--out", required=True, help="output directory (created if missing)")
    p.add_argument(
        "--record",
        metavar="FILE.csv",
        default=None,
        help="also write the run as a recording: the columns `gripperctl record` writes "
        "(LVDT readings included), e.g. for `gripperd identify`",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write plot.png")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr while it runs")
    p.set_defaults(handler=handle)


def _write_recording(buffer: RecordBuffer, path: Path) -> float:
    """Write ``--record``'s file (the daemon's recorder's CSV); returns the time taken."""
    t = time.perf_counter()
    try:
        with atomic_open(path) as fh:
            write_csv(buffer.values(), fh)
    except OSError as exc:
        raise GripperdError(f"--record {path}: cannot write: {exc}") from None
    return time.perf_counter() - t


def handle(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    config = load_from_args(args)
    scenario = load_scenario(args.scenario)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GripperdError(f"{out}: cannot create output directory: {exc.strerror}") from None
    record_path = Path(args.record) if args.record else None
    if record_path is not None and not record_path.parent.is_dir():
        raise GripperdError(
            f"--record {record_path}: the directory {record_path.parent} does not exist"
        )
    buffer = RecordBuffer(scenario_ticks(config, scenario)) if record_path is not None else None
    timing: dict[str, float] = {"load_s": time.perf_counter() - t_start}
    progress = Progress("simulate", scenario.duration_s, enabled=not args.quiet)
    try:
        result = run_scenario(
            config,
            scenario,
            progress=progress.update,
            record=buffer.add if buffer is not None else None,
        )
    finally:
        progress.close()
    timing["loop_s"] = result.wall_s
    t = time.perf_counter()
    summary = summarize(result)
    summary["config"] = str(args.config)
    summary["settings"] = settings_text(args)
    summary["scenario"] = str(args.scenario)
    write_trace(result, out / "trace.csv")
    timing["trace_s"] = time.perf_counter() - t
    written = ["trace.csv"]
    if buffer is not None and record_path is not None:
        timing["record_s"] = _write_recording(buffer, record_path)
    if not args.no_plot:
        t = time.perf_counter()
        try:
            plot_trace(
                trace_columns(result),
                out / "plot.png",
                title=f"{args.scenario} @ {config.control.rate_hz:g} Hz",
            )
            written.append("plot.png")
        except PlotUnavailableError as exc:
            print(f"plot.png skipped: {exc}")
        timing["plot_s"] = time.perf_counter() - t
    timing["command_s"] = time.perf_counter() - t_start
    summary["timing"] = timing
    write_summary(summary, out / "summary.json")
    written.insert(1, "summary.json")
    parts = ", ".join(
        f"{name[:-2]} {timing[name]:.2f} s"
        for name in ("load_s", "loop_s", "trace_s", "record_s", "plot_s")
        if name in timing
    )
    print(
        f"simulated {summary['duration_s']:.3f} s of gripper time: the loop took "
        f"{result.wall_s:.2f} s ({result.realtime_factor:.1f}x real time); the command "
        f"{timing['command_s']:.2f} s after start-up ({parts}); "
        f"wrote {', '.join(written)} to {out}"
        + (f" and the recording {record_path}" if record_path is not None else "")
    )
    print(json.dumps(summary["fingers"], indent=1))
    fault = result.fault
    if fault is None:
        return 0
    print(
        f"fault: the supervisor latched {fault.code} at tick {fault.tick} (t = {fault.t_s:.4f} s): "
        f"{fault.message}; every coil off from then on",
        file=sys.stderr,
    )
    return EXIT_FAULT
