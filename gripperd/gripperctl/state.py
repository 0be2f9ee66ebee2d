"""``gripperctl enable | disable | estop | reset``: the daemon's state changes."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any, Final

from gripperd.gripperctl import argtypes
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import EXIT_OK
from gripperd.protocol.replies import DaemonState

_HELP: Final = {
    "enable": (
        "drive the coils; every finger holds the pose it is in",
        "Enable the controller.  Every finger's target becomes its measured pose, so "
        "nothing moves until a jog.  Refused in fault: reset first.",
        "  gripperctl enable\n  gripperctl reset && gripperctl enable   # after a fault",
    ),
    "disable": (
        "every coil off (the fingers relax to rest)",
        "Disable the controller: every coil off; positions are still read.  In fault the "
        "state stays fault (reset clears it).",
        "  gripperctl disable",
    ),
    "estop": (
        "emergency stop: latch fault 'estop', every coil off at the next tick",
        "Emergency stop.  Always accepted: latches the fault 'estop', every coil is off at "
        "the next tick (on CAN the node latches it too).  Resume with reset, then enable.",
        "  gripperctl estop\n  gripperctl reset && gripperctl enable   # resume",
    ),
    "reset": (
        "clear a latched fault once its cause is gone (ends disabled)",
        "Clear the latched fault.  Refused while the cause holds (the daemon says which); "
        "a cleared fault ends in 'disabled': enable again explicitly.  Outside fault it "
        "does nothing.",
        "  gripperctl reset\n  gripperctl reset && gripperctl enable",
    ),
}


def add_parser(sub: Any) -> None:
    for cmd, (summary, description, examples) in _HELP.items():
        p = sub.add_parser(
            cmd,
            help=summary,
            description=argtypes.paragraph(description),
            epilog=f"examples:\n{examples}",
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        p.set_defaults(handler=_handler(cmd))


def _handler(cmd: str) -> Callable[[argparse.Namespace, Context], int]:
    def handle(_args: argparse.Namespace, ctx: Context) -> int:
        with ctx.client() as client:
            reply = client.change_state(cmd)
        ctx.print(_outcome(cmd, reply.state))
        return EXIT_OK

    return handle


def _outcome(cmd: str, state: DaemonState) -> str:
    if cmd == "estop":
        return (
            f"e-stop latched: state {state}, every coil off; "
            "resume with `gripperctl reset`, then `gripperctl enable`"
        )
    if cmd == "disable" and state is DaemonState.FAULT:
        return "state fault (disable does not clear a fault: `gripperctl reset` does)"
    if cmd == "reset" and state is DaemonState.DISABLED:
        return "state disabled, no fault latched; `gripperctl enable` to drive the fingers"
    return f"state {state}"
