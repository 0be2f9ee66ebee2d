"""``gripperd identify``: the finger plant's figures from a recording of an excitation.

Reads a recording (``gripperctl record``, ``gripperd simulate --record``), fits per finger
the stiffness, the damping, each coil's gain and the actuator lag, and the dead time,
to the simulated gripper's model with the geometry, inertia, coil force and LVDT scale
of ``--config`` (``gripperd.identify``); prints the figures with their 1-sigma and
residuals, and writes ``identified.yaml``, ``identify.json`` and ``fit.png`` to ``--out``.
Exit status 0 when every figure is trustworthy, 1 when one is not (or nothing could be
fitted), 2 for a recording or option it cannot use.  docs/identify.md.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from gripperd.calibration.recording import load_recording
from gripperd.commands.config_options import add_config_options, load_from_args, settings_text
from gripperd.errors import EXIT_FAILURE, EXIT_OK, GripperdError
from gripperd.fileio import atomic_write
from gripperd.gripperctl import argtypes
from gripperd.identify.fit import IdentifyError, Nominal, identify, scipy_least_squares
from gripperd.identify.report import as_json, fit_png, fragment_yaml, summary_text
from gripperd.plot import PlotUnavailableError
from gripperd.progress import Progress

#: The dead times searched, at most [ticks].
MAX_DEAD_TIME_TICKS = 20


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "identify",
        help="fit the finger plant (stiffness, damping, coil gains, lag, dead time) to a recording",
        description="Fit, per finger, the stiffness, the damping, each coil's gain and the "
        "actuator lag, and the dead time, to RECORDING (a recording of an open-loop "
        "excitation from rest: `gripperctl record`, or `gripperd simulate --record` of "
        "config/scenarios/excitation.yaml), with the simulated gripper's model and the "
        "geometry, inertia, coil force and LVDT scale of CONFIG.  Prints each figure with "
        "its 1-sigma and the residual; writes DIR/identified.yaml (a configuration "
        "fragment), DIR/identify.json and, with the plot extra, DIR/fit.png.  Needs scipy "
        "(pip install 'gripperd[identify]').",
        epilog="Example: gripperd identify --config config/sim.yaml out/excitation.csv "
        "--out out/identify",
    )
    add_config_options(p)
    p.add_argument("recording", metavar="RECORDING.csv", help="the recording to fit")
    p.add_argument("--out", default="out/identify", help="output directory (created if missing)")
    p.add_argument(
        "--force-level",
        type=argtypes.bounded(1e-3, 1.0, "--force-level"),
        default=1.0,
        metavar="F",
        help="the force level (0..1] the coils were fired at, which a recording does not "
        "hold: 1 for open-loop scenarios, control.force_fraction for closed loop "
        "(default 1)",
    )
    p.add_argument(
        "--fingers",
        type=argtypes.fingers,
        default=None,
        metavar="LIST",
        help="the fingers to identify, e.g. 0,2 (default: every finger in the recording)",
    )
    p.add_argument(
        "--max-dead-time-ticks",
        type=_dead_time,
        default=8,
        metavar="N",
        help=f"the longest dead time searched, in ticks (default 8, at most {MAX_DEAD_TIME_TICKS})",
    )
    p.add_argument(
        "--ticks",
        action="store_true",
        help="take every row as one control period whatever its recorded time (a "
        "simulated gripper or gripperd node, whose plant advances one period per tick, "
        "recorded by a loop that skipped deadlines); never for a real gripper",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write fit.png")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(handler=handle)


def _dead_time(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not 0 <= value <= MAX_DEAD_TIME_TICKS:
        raise argparse.ArgumentTypeError(f"must be in 0..{MAX_DEAD_TIME_TICKS}, got {text}")
    return value


def handle(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    config = load_from_args(args)
    scipy_least_squares()  # before any work: say at once how to install it
    path = Path(args.recording)
    recording = load_recording(path, config.control.period_s, in_ticks=args.ticks)
    wanted = args.fingers if args.fingers is not None else sorted(recording.fingers)
    absent = [f for f in wanted if f not in recording.fingers]
    if absent:
        raise GripperdError(
            f"{path} has no finger {absent[0]} (it has {sorted(recording.fingers)})"
        )
    records = [recording.fingers[f] for f in wanted]
    silent = [r.finger for r in records if not any(r.pulses())]
    if len(silent) == len(records):
        raise IdentifyError(
            f"{path}: no coil fires for finger(s) {', '.join(map(str, silent))}: nothing to "
            "identify; record an open-loop excitation (config/scenarios/excitation.yaml)"
        )
    for f in silent:
        print(f"finger {f}: no coil fires in the recording, not identified", file=sys.stderr)
    records = [r for r in records if r.finger not in silent]
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise GripperdError(f"{out}: cannot create output directory: {exc.strerror}") from None
    sim = config.hal.sim
    params = config.finger_params  # each finger's configured figures (fingers:)
    nominal = [
        Nominal(
            p.bending_stiffness_nm_per_rad,
            p.damping_nms_per_rad,
            sim.actuator_lag_s,
            sim.dead_time_ticks,
        )
        for p in params
    ]
    progress = Progress("identify", 3 * len(records), enabled=not args.quiet, unit="fits")
    progress.update(0)
    try:
        ident = identify(
            records,
            params,
            config.control.period_s,
            nominal,
            force_level=args.force_level,
            substeps=sim.substeps,
            max_dead_time_ticks=args.max_dead_time_ticks,
            progress=lambda n: progress.update(min(n, progress.total_s)),
        )
    finally:
        progress.close()
    if recording.late_ticks:
        ident.warnings.append(
            f"{recording.late_ticks} tick(s) of the recording were late by more than half a "
            "period: the fit takes every row as one period"
        )
    elapsed = time.perf_counter() - t_start
    date = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    residuals = ", ".join(
        f"finger {f.finger} {f.fit.residual_counts:.3g} counts RMS (noise {f.noise_counts:.3g})"
        for f in ident.fingers
    )
    header = [
        f"gripperd identify, {date}: from {path} ({recording.duration_s:.3g} s at "
        f"{1.0 / recording.period_s:.6g} Hz, force level {args.force_level:g})",
        f"with {args.config}" + (f" {' '.join(settings_text(args))}" if args.settings else ""),
        f"residuals: {residuals}",
        "trustworthy" if ident.trustworthy else "NOT TRUSTWORTHY: see identify.json's warnings",
        "",
        "`fingers:` per finger (coil_gains: each bellow's coil force over finger.coil_force_n);",
        "hal.sim: the actuator's figures, for the simulated gripper to mirror this one.",
    ]
    written = ["identified.yaml", "identify.json"]
    atomic_write(out / "identified.yaml", fragment_yaml(ident, header).encode())
    context = {
        "date": date,
        "recording": str(path),
        "config": str(args.config),
        "settings": settings_text(args),
        "duration_s": recording.duration_s,
        "rate_hz": 1.0 / recording.period_s,
        "wall_s": elapsed,
    }
    atomic_write(
        out / "identify.json",
        (json.dumps(as_json(ident, context), indent=2, sort_keys=True) + "\n").encode(),
    )
    print(summary_text(ident))
    if not args.no_plot:
        try:
            atomic_write(out / "fit.png", fit_png(ident, title=str(path)))
            written.append("fit.png")
        except PlotUnavailableError as exc:
            print(f"fit.png skipped: {exc}")
    print(
        f"\nidentified {len(ident.fingers)} finger(s) in {elapsed:.1f} s; wrote "
        f"{', '.join(written)} to {out}"
    )
    if ident.trustworthy:
        return EXIT_OK
    print("not every figure is trustworthy: see the warnings above", file=sys.stderr)
    return EXIT_FAILURE
