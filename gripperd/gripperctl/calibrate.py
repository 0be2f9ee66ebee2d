"""``gripperctl calibrate zero | wiring | excite | identify``: commission through the daemon.

Each measuring step checks the daemon is *disabled*, has it record (``record``), reads
the recording from its record.directory, analyses it (``gripperd.calibration``), prints
what it found and, when everything is sound, sends the result to the daemon
(``calibrate``), which merges it into the calibration file: in force at the next start.
``wiring`` and ``excite`` pulse each coil in turn (``pulse``: bounded by the daemon's
calibration.max_pulse_level and max_pulse_s, the supervisor armed).
docs/commissioning.md.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from gripperd.gripperctl import argtypes
from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import EXIT_OK, CtlError, RefusedError, UsageError
from gripperd.gripperctl.record import wait_written
from gripperd.protocol.replies import CalibrateReply, CalibrationStatus, DaemonState, StatusReply
from hal.types import COILS_PER_FINGER, N_FINGERS

if TYPE_CHECKING:
    from gripperd.calibration.recording import Recording

#: Rest recorded before the first pulse and after the last [s].
_LEAD_S: Final = 0.3


class CalibrationRefusedError(CtlError):
    """A measurement that must not be stored (a finger moved, a fault, a dead coil...)."""


def _step(steps: Any, name: str, summary: str, description: str, examples: str) -> Any:
    """One step's parser: its help, its paragraph, its examples."""
    return steps.add_parser(
        name,
        help=summary,
        description=argtypes.paragraph(description),
        epilog=f"examples:\n{examples}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def _fingers_option(p: Any) -> None:
    p.add_argument(
        "--fingers", type=argtypes.fingers, default=tuple(range(N_FINGERS)), metavar="0,1,2"
    )


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "calibrate",
        help="commission the gripper: LVDT zero, coil wiring (docs/commissioning.md)",
        description=argtypes.paragraph(
            "Measure what the configuration cannot know about this gripper and store it in "
            "the daemon's calibration file (in force when gripperd starts again).  Run with "
            "the daemon disabled: zero first, then wiring."
        ),
        epilog="examples:\n"
        "  gripperctl disable && gripperctl calibrate zero\n"
        "  gripperctl calibrate wiring --apply\n"
        "  sudo systemctl restart gripperd   # the calibration is in force from the start",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    steps = p.add_subparsers(dest="step", metavar="STEP", required=True)
    z = _step(
        steps,
        "zero",
        "each LVDT's reading with the fingers relaxed at rest: its offset",
        "With the coils off the fingers relax to straight; average every LVDT over "
        "--seconds and store the offsets.  Refused while a finger moves (spread or "
        "drift above --max-spread-um) or when an offset is implausible (above "
        "--max-offset-um: a broken or unplugged sensor).",
        "  gripperctl disable && gripperctl calibrate zero",
    )
    z.add_argument(
        "--seconds", type=argtypes.bounded(0.5, 30, "--seconds"), default=2.0, metavar="S"
    )
    z.add_argument(
        "--max-spread-um",
        type=argtypes.bounded(0.5, 500, "--max-spread-um"),
        default=10.0,
        metavar="UM",
    )
    z.add_argument(
        "--max-offset-um",
        type=argtypes.bounded(1, 5000, "--max-offset-um"),
        default=500.0,
        metavar="UM",
    )
    z.add_argument("--dry-run", action="store_true", help="measure and print, store nothing")
    z.set_defaults(handler=handle_zero)
    w = _step(
        steps,
        "wiring",
        "pulse each coil; check it pushes its own bellow; propose the maps that fix it",
        "For each finger, each coil in turn: a short pulse from rest at reduced force, "
        "and the LVDTs' answer matched against the three bellows' torque directions "
        "(90, 210, 330 deg).  Reports per coil: OK, pushes another bellow (swapped), "
        "reversed, dead; an LVDT that reads reversed.  With --apply the maps that fix "
        "it go to the calibration file.  The pulses cannot tell a swapped pair of coils "
        "from a swapped pair of LVDTs (a mirrored finger): --fix says which to remap.",
        "  gripperctl calibrate wiring\n"
        "  gripperctl calibrate wiring --apply\n"
        "  gripperctl calibrate wiring --apply --fix lvdts   # the LVDT cables were swapped",
    )
    w.add_argument("--level", type=argtypes.bounded(0.01, 1, "--level"), default=0.2)
    w.add_argument(
        "--pulse-ms", type=argtypes.bounded(1, 200, "--pulse-ms"), default=10.0, metavar="MS"
    )
    w.add_argument(
        "--settle",
        type=argtypes.bounded(0.2, 5, "--settle"),
        default=0.8,
        metavar="S",
        help="rest after each pulse",
    )
    w.add_argument(
        "--min-move-deg",
        type=argtypes.bounded(0.01, 10, "--min-move-deg"),
        default=0.3,
        metavar="DEG",
        help="a pulse that moves a finger less is a dead coil (default 0.3)",
    )
    _fingers_option(w)
    w.add_argument("--apply", action="store_true", help="store the maps that fix what was found")
    w.add_argument(
        "--fix",
        choices=("auto", "coils", "lvdts"),
        default="auto",
        help="which map a swap is fixed on (default auto: the one that leaves fewer maps "
        "away from 1 2 3, the coils on a tie)",
    )
    w.set_defaults(handler=handle_wiring)
    e = _step(
        steps,
        "excite",
        "pulse every coil at three lengths and save the recording, for gripperd identify",
        "From rest, pulse each coil of each finger for 2, 4 and 8 ms at --level (the "
        "rest between them counted in the loop's ticks), record it all and copy the "
        "recording to FILE: the excitation gripperd identify fits the plant to.  Run it "
        "once the wiring is right (calibrate wiring says every coil is OK).",
        "  gripperctl calibrate excite out/excite.csv\n"
        "  gripperd identify --config FILE out/excite.csv --force-level 0.5 --out out/identify",
    )
    e.add_argument("--level", type=argtypes.bounded(0.01, 1, "--level"), default=0.5)
    e.add_argument(
        "--rest",
        type=argtypes.bounded(0.05, 2, "--rest"),
        default=0.15,
        metavar="S",
        help="after each pulse",
    )
    _fingers_option(e)
    e.add_argument("file", metavar="FILE.csv", help="where to save the recording")
    e.set_defaults(handler=handle_excite)
    i = _step(
        steps,
        "identify",
        "store what gripperd identify fitted (coil gains, stiffness, damping)",
        "Send the per-finger figures of a gripperd identify fragment (its fingers: "
        "coil_gains, bending_stiffness_nm_per_rad, damping_nms_per_rad) to the daemon "
        "for its calibration file.  The actuator lag and dead time stay in the fragment "
        "(hal.sim: for a simulated gripper that mirrors this one).",
        "  gripperctl calibrate identify out/identify/identified.yaml",
    )
    i.add_argument("fragment", metavar="IDENTIFIED.yaml")
    i.add_argument(
        "--force",
        action="store_true",
        help="store the fingers identify did not find trustworthy too (see its warnings)",
    )
    i.set_defaults(handler=handle_identify)


def _check_nothing_pending(status: StatusReply) -> None:
    """A step that stores builds on the calibration in force: none may wait for a restart."""
    cal = status.calibration
    if cal is not None and cal.written_since_start:
        raise UsageError(
            f"a calibration was written since gripperd started ({cal.written_since_start}) "
            "and is not in force yet: restart gripperd first (sudo systemctl restart "
            "gripperd), then run this step"
        )


def _state_text(status: StatusReply) -> str:
    """The daemon's state, with its latched fault."""
    fault = status.fault
    return f"{status.state}" + (f" ({fault.code}: {fault.message})" if fault else "")


def _calibration_of(status: StatusReply) -> CalibrationStatus:
    if status.calibration is None:
        raise CtlError("this gripperd has no calibration file (an older version?)")
    return status.calibration


def _check_disabled(status: StatusReply) -> None:
    if status.state is not DaemonState.DISABLED:
        raise UsageError(
            f"calibrate needs the daemon disabled (coils off), it is {_state_text(status)}: "
            "gripperctl disable (or reset, then disable)"
        )


def _record(
    client: ControlClient,
    ctx: Context,
    seconds: float,
    name: str,
    period_s: float,
    during: Callable[[], None] | None = None,
) -> tuple[Recording, str]:
    """Record ``seconds`` (running ``during`` meanwhile); the recording, read, and the
    daemon's file."""
    from gripperd.calibration.recording import RecordingError, load_recording  # noqa: PLC0415

    reply = client.record(seconds, name)
    ctx.print(f"recording {seconds:g} s to {reply.path} ...")
    if during is not None:
        during()
    wait_written(client, reply.path, 4.0 * seconds + 30.0)  # a loop in slow motion
    try:
        # The analyses count ticks: a loop that skipped deadlines is no error here.
        return load_recording(Path(reply.path), period_s, in_ticks=True), reply.path
    except RecordingError as exc:
        raise CtlError(str(exc)) from None


def _stamp() -> str:
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())


def handle_zero(args: argparse.Namespace, ctx: Context) -> int:
    from gripperd.calibration.zero import zero_offsets  # noqa: PLC0415 - numpy

    with ctx.client() as client:
        status = client.status()
        _check_disabled(status)
        if not args.dry_run:
            _check_nothing_pending(status)
        in_force = [f["lvdt_offset_m"] for f in _calibration_of(status).fingers]
        recording, _ = _record(
            client, ctx, args.seconds, f"calibrate-zero-{_stamp()}.csv", 1.0 / status.loop.rate_hz
        )
        result = zero_offsets(
            recording,
            in_force,
            max_spread_m=args.max_spread_um * 1e-6,
            max_offset_m=args.max_offset_um * 1e-6,
        )
        for f in range(N_FINGERS):
            cells = ", ".join(
                f"{result.offset_m[f][b] * 1e6:+.2f} um (spread {result.spread_m[f][b] * 1e6:.2f})"
                for b in range(COILS_PER_FINGER)
            )
            ctx.print(f"finger {f} offsets: {cells}")
        if result.problems:
            raise CalibrationRefusedError(
                "zero refused, nothing stored:\n  " + "\n  ".join(result.problems)
            )
        if args.dry_run:
            ctx.print("dry run: nothing stored")
            return EXIT_OK
        summary = f"{result.samples} samples over {args.seconds:g} s, max spread " + (
            f"{max(max(s) for s in result.spread_m) * 1e6:.2f} um"
        )
        reply = _store(
            client, "zero", [{"lvdt_offset_m": list(o)} for o in result.offset_m], summary
        )
    ctx.print(reply.message)
    return EXIT_OK


def _store(client: ControlClient, step: str, fingers: list[Any], summary: str) -> CalibrateReply:
    from gripperd.gripperctl.client import typed  # noqa: PLC0415

    reply = client.command("calibrate", step=step, fingers=fingers, summary=summary)
    return typed(CalibrateReply, "calibrate", reply)


def handle_wiring(args: argparse.Namespace, ctx: Context) -> int:
    from gripperd.calibration.wiring import analyse, proposal  # noqa: PLC0415 - numpy

    pulses = [
        (f, k, args.pulse_ms * 1e-3) for f in args.fingers for k in range(1, COILS_PER_FINGER + 1)
    ]
    with ctx.client() as client:
        status = client.status()
        _check_disabled(status)
        if args.apply:
            _check_nothing_pending(status)
        in_force = _calibration_of(status).fingers
        recording, _ = _pulse_train(
            client, ctx, status, pulses, args.level, args.settle, f"calibrate-wiring-{_stamp()}.csv"
        )
        results = analyse(recording, min_move_deg=args.min_move_deg, fingers=args.fingers)
        for w in results:
            for line in w.lines():
                ctx.print(line)
        problems = [p for w in results for p in w.problems()]
        if problems:
            raise CalibrationRefusedError(
                "the wiring cannot be fixed by a map:\n  " + "\n  ".join(problems)
            )
        fixes = {w.finger: proposal(w, dict(in_force[w.finger]), args.fix) for w in results}
        if all(fix is None for fix in fixes.values()):
            ctx.print("wiring: every coil pushes its own bellow; nothing to change")
            return EXIT_OK
        for f, fix in fixes.items():
            if fix is not None:
                ctx.print(
                    f"finger {f} proposed: coil_channels {fix['coil_channels']}, lvdt_channels "
                    f"{fix['lvdt_channels']}, lvdt_signs {fix['lvdt_signs']}"
                )
        if any(w.permuted for w in results):
            ctx.print(
                f"(--fix {args.fix}: the pulses cannot tell swapped coils from swapped LVDTs "
                "(a mirrored finger moves the same); check the cables, choose with --fix, "
                "and after the restart jog each finger to phi 120 to see it lean bellow 2's way)"
            )
        if not args.apply:
            ctx.print("not stored: run again with --apply to store these maps")
            return EXIT_OK
        found = "; ".join(
            f"finger {w.finger}: " + ", ".join(c.status for c in w.coils) for w in results
        )
        measured = [fixes.get(f) for f in range(N_FINGERS)]
        reply = _store(
            client, "wiring", measured, f"pulses {args.level:g} x {args.pulse_ms:g} ms: {found}"
        )
    ctx.print(reply.message)
    return EXIT_OK


#: The lengths of the excitation's pulses [s]: short ones show the dead time and the lag.
_EXCITATION_S: Final = (0.002, 0.004, 0.008)


def handle_excite(args: argparse.Namespace, ctx: Context) -> int:
    from gripperd.gripperctl.record import check_destination, copy_atomic  # noqa: PLC0415

    dest = Path(args.file)
    check_destination(dest)
    pulses = [
        (f, k, length)
        for f in args.fingers
        for k in range(1, COILS_PER_FINGER + 1)
        for length in _EXCITATION_S
    ]
    with ctx.client() as client:
        status = client.status()
        _check_disabled(status)
        _calibration_of(status)
        _, source = _pulse_train(
            client, ctx, status, pulses, args.level, args.rest, f"calibrate-excite-{_stamp()}.csv"
        )
    copy_atomic(Path(source), dest)
    ctx.print(f"saved {dest}; identify it with the force level of its pulses:")
    ctx.print(f"  gripperd identify --config CONFIG {dest} --force-level {args.level:g} --out DIR")
    return EXIT_OK


def _trusted_fingers(path: Path, n: int, *, force: bool) -> set[int]:
    """The fingers identify found trustworthy (its identify.json beside the fragment);
    every one with ``force``.  Refused (``CalibrationRefusedError``) otherwise."""
    import json  # noqa: PLC0415

    if force:
        return set(range(n))
    report = path.with_name("identify.json")
    try:
        fingers = json.loads(report.read_text())["fingers"]
        trusted = {int(f["finger"]) for f in fingers if f["trustworthy"] is True}
        named = {int(f["finger"]) for f in fingers}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CalibrationRefusedError(
            f"cannot tell whether the fit is trustworthy: {report} ({exc}); keep identify's "
            "output together, or --force"
        ) from None
    doubtful = sorted(named - trusted)
    if doubtful:
        raise CalibrationRefusedError(
            f"identify did not find finger(s) {', '.join(map(str, doubtful))} trustworthy "
            f"({report}'s warnings): record again, or --force to store them anyway"
        )
    return trusted


def _fit_summary(path: Path) -> str:
    """The fragment's name and its figures of fit (its ``# residuals:`` comment)."""
    for line in path.read_text().splitlines():
        if line.startswith("# residuals:"):
            return f"{path.name}: {line.removeprefix('# ').strip()}"
    return f"{path.name} (no residuals in it)"


def handle_identify(args: argparse.Namespace, ctx: Context) -> int:
    import yaml  # noqa: PLC0415 - only this step reads YAML

    from gripperd.calibration.file import STEP_KEYS  # noqa: PLC0415

    identified = STEP_KEYS["identify"]
    path = Path(args.fragment)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise UsageError(f"cannot read {path}: {exc}") from None
    fingers = data.get("fingers") if isinstance(data, dict) else None
    if not isinstance(fingers, list) or not 1 <= len(fingers) <= N_FINGERS:
        raise UsageError(f"{path} has no fingers: list (a gripperd identify fragment)")
    for f, entry in enumerate(fingers):
        if not isinstance(entry, dict):
            raise UsageError(f"{path}: fingers[{f}] is not a mapping of figures")
    trusted = _trusted_fingers(path, len(fingers), force=args.force)
    measured: list[dict[str, Any] | None] = []
    for f, entry in enumerate(fingers):
        picked = {k: v for k, v in entry.items() if k in identified}
        measured.append(picked if picked and f in trusted else None)
    if not any(measured):
        raise UsageError(f"{path}: no trustworthy finger has {', '.join(identified)}")
    with ctx.client() as client:
        status = client.status()
        _calibration_of(status)
        _check_nothing_pending(status)
        reply = _store(client, "identify", measured, _fit_summary(path))
    ctx.print(reply.message)
    return EXIT_OK


def _pulse_train(
    client: ControlClient,
    ctx: Context,
    status: StatusReply,
    pulses: list[tuple[int, int, float]],
    level: float,
    rest_s: float,
    name: str,
) -> tuple[Recording, str]:
    """Record while ``pulses`` (finger, coil, seconds) fire at ``level``, each followed by
    ``rest_s`` of the loop's ticks; the recording read, and the daemon's file."""
    rate = status.loop.rate_hz
    seconds = _LEAD_S + len(pulses) * rest_s + sum(p[2] for p in pulses) + 1.0  # margin

    def fire() -> None:
        # Rest is counted in the loop's ticks, not wall time: a loaded machine, or a
        # loop in slow motion, runs fewer ticks a second than its rate.
        ticks = _wait_ticks(client, client.status().loop.ticks + round(_LEAD_S * rate))
        for finger, coil, pulse_s in pulses:
            _pulse(client, finger, coil, level, pulse_s)
            ticks = _wait_ticks(client, ticks + round((pulse_s + rest_s) * rate))

    return _record(client, ctx, seconds, name, 1.0 / rate, fire)


def _wait_ticks(client: ControlClient, ticks: int) -> int:
    """Poll ``status`` until the loop has run ``ticks`` ticks; the ticks run by then."""
    deadline = time.monotonic() + 120.0
    while True:
        status = client.status()
        if status.loop.ticks >= ticks:
            return status.loop.ticks
        if status.state is not DaemonState.DISABLED:
            raise CalibrationRefusedError(
                f"aborted: the daemon is {_state_text(status)} (coils off)"
            )
        if time.monotonic() > deadline:
            raise CtlError(f"the loop did not reach tick {ticks} within 120 s")
        time.sleep(0.02)


def _pulse(client: ControlClient, finger: int, coil: int, level: float, seconds: float) -> None:
    """One pulse; its refusal (the daemon is no longer disabled: a fault, an e-stop)
    aborts the whole train."""
    try:
        client.command("pulse", finger=finger, coil=coil, level=level, seconds=seconds)
    except RefusedError as exc:
        raise CalibrationRefusedError(
            f"aborted before finger {finger} coil {coil}: {exc} (coils off)"
        ) from None
