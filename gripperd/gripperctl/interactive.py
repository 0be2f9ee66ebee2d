"""``gripperctl jog --interactive``: jog the fingers from the keyboard, with a live status.

However it ends, every finger is re-targeted to its measured pose (``hold_in_place``) and
the terminal is restored.  The keys and the way out: docs/gripperctl.md.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from collections.abc import Callable
from types import FrameType
from typing import Any, Final, TextIO, TypeVar

from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_UNREACHABLE,
    ConnectionLostError,
    CtlError,
    ProtocolError,
    RefusedError,
    UnreachableError,
    UsageError,
)
from gripperd.gripperctl.render import fault_text, num, phi_cell
from gripperd.gripperctl.terminal import RawTerminal
from gripperd.gripperctl.tilt import polar_pose, pose_xy
from gripperd.protocol.replies import DaemonState, FingerStatus, JogReply, StateReply, StatusReply
from hal.types import N_FINGERS

T = TypeVar("T")

STEPS_DEG: Final = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
"""The steps ``+``/``-`` go through, degrees."""
MOVES: Final = {"right": (1.0, 0.0), "left": (-1.0, 0.0), "up": (0.0, 1.0), "down": (0.0, -1.0)}
"""Arrow key -> direction in the tilt plane (x, y)."""
HELP: Final = (
    "gripperctl interactive jog: arrows move the selected finger by one step in the tilt "
    "plane (right +x, up +y)\n"
    "  0 1 2 select finger   + - step   SPACE e-stop   e enable   d disable   r reset   "
    "q quit\n"
    "  leaving (q, Ctrl-C, lost connection) re-targets every finger to its measured pose"
)
_KEYS_TEXT: Final = "arrows move, 0-2 select, +/- step, space e-stop, e/d/r, q quit"


class JogSession:
    """The state of the interactive mode and what each key does; no terminal I/O here.

    ``client`` errors that mean the daemon is gone (``UnreachableError``,
    ``ProtocolError``) propagate; a refused command only sets ``message``.  The
    connection survives the daemon dropping idle clients: the client reconnects before
    the next request, a status poll is repeated once on a new connection if the old one
    is lost under it, and a command lost that way is reported, not repeated.
    """

    def __init__(self, client: ControlClient, finger: int = 0, step_deg: float = 1.0) -> None:
        self.client = client
        self.finger = finger
        self.step_deg = step_deg
        self.status: StatusReply | None = None
        self.message = "ready"
        self.done = False
        self.exit_code = EXIT_OK
        self.jogs = 0

    def refresh(self) -> None:
        """Fetch a new status (a refused one, e.g. a loop timeout, keeps the last)."""
        try:
            self.status = self.client.status()
        except RefusedError as exc:
            self.message = f"status refused: {exc.error}"

    def handle_key(self, key: str) -> None:
        """Do what ``key`` means (see the module docstring)."""
        if key in MOVES:
            dx, dy = MOVES[key]
            self._jog(dx * self.step_deg, dy * self.step_deg)
        elif key.isdigit():
            self._select(int(key))
        elif key in ("+", "="):
            self.step_deg = min(
                (s for s in STEPS_DEG if s > self.step_deg * 1.0001), default=self.step_deg
            )
            self.message = f"step {self.step_deg:g} deg"
        elif key in ("-", "_"):
            self.step_deg = max(
                (s for s in STEPS_DEG if s < self.step_deg / 1.0001), default=self.step_deg
            )
            self.message = f"step {self.step_deg:g} deg"
        elif key == "space":
            self.estop()
        elif key in ("e", "d", "r"):
            cmd = {"e": "enable", "d": "disable", "r": "reset"}[key]

            def changed(reply: StateReply) -> str:
                return f"{cmd}: state {reply.state}"

            self._command(cmd, lambda: self.client.change_state(cmd), changed)
        elif key in ("q", "Q", "ctrl-d"):
            self.done = True
        elif key in ("ctrl-c", "ctrl-\\"):
            self.done = True
            self.exit_code = EXIT_INTERRUPTED
        elif key == "ctrl-z":
            self.message = "suspending is off in this mode (a finger could go on moving): q quits"
        else:
            self.message = f"{key!r} does nothing here: {_KEYS_TEXT}"

    def _select(self, finger: int) -> None:
        if 0 <= finger < N_FINGERS:
            self.finger = finger
            self.message = f"finger {finger} selected"
        else:
            self.message = f"no finger {finger}: the gripper has fingers 0 to {N_FINGERS - 1}"

    def _jog(self, dx: float, dy: float) -> None:
        f = self.finger

        def done(reply: JogReply) -> str:
            self.jogs += 1
            return (
                f"jog finger {f} dx {dx:+g} dy {dy:+g}: target alpha "
                f"{num(reply.target_alpha_deg)} phi {phi_cell(reply.target)}"
            )

        self._command("jog", lambda: self.client.jog(f, dx_deg=dx, dy_deg=dy), done)

    def estop(self) -> None:
        """Send ``estop``; if the connection is gone, once more on a new connection."""
        try:
            try:
                reply = self.client.change_state("estop")
            except UnreachableError:
                self.client.close()
                reply = self.client.change_state("estop")  # raises again when it is gone
        except RefusedError as exc:
            self.message = f"E-STOP NOT CONFIRMED: {exc.error}; press space again"
            return
        self.message = f"E-STOP: state {reply.state}; r resets, then e enables"

    def _command(self, cmd: str, send: Callable[[], T], describe: Callable[[T], str]) -> None:
        try:
            reply = send()
        except RefusedError as exc:
            self.message = f"{cmd} refused: {exc.error}"
            return
        except ConnectionLostError:
            # Lost in the very moment: not repeated (a relative jog would add up twice).
            # The next status poll connects again, or ends the mode if gripperd is gone.
            self.client.close()
            self.message = (
                f"the connection was lost before gripperd answered {cmd}: not repeated; "
                "check the status, then press again"
            )
            return
        self.message = describe(reply)

    def lines(self, width: int) -> list[str]:
        """The status area: state and fault, one row per finger, the last message."""
        s = self.status
        rows = [
            f"state {s.state if s is not None else '?'}   step {self.step_deg:g} deg   "
            f"fault: {fault_text(s.fault if s is not None else None)}",
            "   finger   alpha     phi       x       y   tgt x   tgt y  coil  settled",
        ]
        fingers = s.fingers if s is not None else ()
        for i in range(N_FINGERS):
            mark = ">" if i == self.finger else " "
            rows.append(f" {mark} {i:>6} " + _finger_cells(fingers[i] if fingers else None))
        rows.append(f"> {self.message}")
        return [r[: max(10, width - 1)] for r in rows]


def _finger_cells(f: FingerStatus | None) -> str:
    """A finger's row of the status area (all ``-`` before the first status)."""
    if f is None:
        return " ".join(f"{'-':>7}" for _ in range(6)) + f" {'-':>5}  no"
    tx, ty = pose_xy(f.target) or (None, None)
    return (
        f"{num(f.alpha_deg):>7} {phi_cell(f.measured):>7}"
        f" {num(f.x_deg):>7} {num(f.y_deg):>7}"
        f" {num(tx):>7} {num(ty):>7}"
        f" {num(f.coil, 'd'):>5}  {'yes' if f.settled else 'no'}"
    )


def hold_in_place(client: ControlClient) -> str:
    """Re-target every finger to its measured pose if enabled; disable if one cannot be.

    Returns what was done, in words.  Raises ``UnreachableError`` / ``ProtocolError`` when
    nothing can be sent.
    """
    status = client.status()
    state = status.state
    if state is DaemonState.FAULT:
        return "gripperd is in fault: every coil is off, no finger is driven"
    if state is not DaemonState.ENABLED:
        return f"gripperd is {state}: no finger is driven"
    failed: list[str] = []
    for i, f in enumerate(status.fingers):
        pose = polar_pose(f.measured)  # from x/y where phi is not defined (near the centre)
        if pose is None:
            failed.append(f"finger {i}: its pose is unknown")
            continue
        alpha, phi = pose
        try:
            client.jog(i, alpha_deg=alpha, phi_deg=phi)
        except RefusedError as exc:
            failed.append(f"finger {i}: {exc.error}")
    if not failed:
        return "every finger re-targeted to its measured pose: they hold where they are"
    reply = client.change_state("disable")
    return (
        f"could not re-target {'; '.join(failed)}; disabled instead (state "
        f"{reply.state}, every coil off)"
    )


def leave(client: ControlClient) -> tuple[str, int]:
    """``hold_in_place``, with one reconnection if the connection was lost.

    Returns what happened in words and an exit code: 0 done, 3 gripperd unreachable, 1
    refused.
    """
    for attempt in (1, 2):
        try:
            return hold_in_place(client), EXIT_OK
        except (UnreachableError, ProtocolError) as exc:
            client.close()
            if attempt == 2:
                return (
                    f"could not reach gripperd to stop the fingers ({exc}); the daemon's "
                    "state is what it is: each finger keeps its last target.  Check with "
                    "`gripperctl status`, stop with `gripperctl estop`",
                    EXIT_UNREACHABLE,
                )
        except RefusedError as exc:
            return f"could not stop the fingers: {exc}", EXIT_REFUSED
    raise AssertionError("unreachable")  # pragma: no cover


class _Screen:
    """Draws the status area in place: after the first draw, the cursor goes back up."""

    def __init__(self, out: TextIO, fd: int) -> None:
        self.out = out
        self.fd = fd
        self.drawn = 0

    def width(self) -> int:
        try:
            return os.get_terminal_size(self.fd).columns
        except OSError:
            return 80

    def draw(self, lines: list[str]) -> None:
        up = f"\r\x1b[{self.drawn - 1}A" if self.drawn > 1 else "\r"
        self.out.write(up + "\n".join("\x1b[2K" + line for line in lines))
        self.out.flush()
        self.drawn = len(lines)


class _Signals:
    """SIGTERM and SIGHUP end the mode through ``SystemExit(128 + signum)``, so that the
    cleanup runs; once ``leaving`` is set they (and SIGINT) are only noted, so nothing
    interrupts the stop of the fingers.
    """

    SIGNALS: Final = (signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.leaving = False
        self.late: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        self._old = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        self._old[signal.SIGINT] = signal.signal(signal.SIGINT, self._interrupt)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._old.items():
            signal.signal(s, handler)

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if self.leaving:
            self.late = 128 + signum
            return
        raise SystemExit(128 + signum)

    def _interrupt(self, _signum: int, _frame: FrameType | None) -> None:
        if self.leaving:
            self.late = EXIT_INTERRUPTED
            return
        raise KeyboardInterrupt


def run_interactive(
    ctx: Context, first_finger: int = 0, step_deg: float = 1.0, interval_s: float = 0.1
) -> int:
    """The interactive mode on this process's terminal; its exit code."""
    stdin, out = sys.stdin, ctx.out
    if not (stdin.isatty() and out.isatty()):
        raise UsageError("jog --interactive needs a terminal (stdin and stdout)")
    client = ctx.client().connect()  # a daemon that is not there: say so before anything
    session = JogSession(client, first_finger, step_deg)
    session.refresh()
    print(HELP, file=out, flush=True)
    screen = _Screen(out, stdin.fileno())
    failure: BaseException | None = None
    left = EXIT_UNREACHABLE
    with _Signals() as signals:
        try:
            with RawTerminal(stdin.fileno(), out) as term:
                _loop(session, term, screen, interval_s)
        except (UnreachableError, ProtocolError, EOFError) as exc:
            failure = exc
        finally:
            signals.leaving = True  # from here on signals are noted, not obeyed
            with contextlib.suppress(OSError, ValueError):
                text, left = leave(client)
                out.write(f"\ngripperctl: {text}\n")
                out.flush()
            client.close()
    if isinstance(failure, CtlError):
        raise failure
    if isinstance(failure, EOFError):  # the terminal hung up: as SIGHUP would
        return 128 + signal.SIGHUP
    if left != EXIT_OK:
        return left
    return signals.late if signals.late is not None else session.exit_code


def _loop(session: JogSession, term: RawTerminal, screen: _Screen, interval_s: float) -> None:
    """Draw, read keys (at most until the next poll), act, poll; until ``session.done``."""
    next_poll = time.monotonic() + interval_s
    while not session.done:
        screen.draw(session.lines(screen.width()))
        keys = term.read_keys(max(0.0, next_poll - time.monotonic()))
        for key in keys:
            session.handle_key(key)
            if session.done:
                return
        if keys or time.monotonic() >= next_poll:
            session.refresh()
            next_poll = time.monotonic() + interval_s
