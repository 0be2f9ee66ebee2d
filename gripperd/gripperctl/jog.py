"""``gripperctl jog``: give one finger a new target, and optionally wait until it settles.

Absolute (``--alpha DEG --phi DEG``) or relative in the tilt plane from the finger's
current *target* (``--dx DEG --dy DEG``, so repeated jogs add up and a path through the
centre is a straight line).  ``--wait`` polls ``status`` every ``--interval`` seconds until
the finger is settled on this target (exit 0), the wait times out (exit 5), or the state
changes under it (a fault, a disable, another target: exit 1).  ``--interactive`` starts
the terminal jog mode (``gripperd.gripperctl.interactive``).
"""

from __future__ import annotations

import argparse
import time
from typing import Any, Final

from gripperd.gripperctl import argtypes
from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import EXIT_OK, CtlError, UsageError, WaitTimeoutError
from gripperd.gripperctl.render import fault_text, num, pose_text
from gripperd.gripperctl.tilt import distance_at_most_deg, distance_deg, pose_xy
from gripperd.protocol.replies import DaemonState, FingerStatus, JogReply, StatusReply

SAME_TARGET_DEG: Final = 0.05
"""Two targets closer than this in the tilt plane are the same (the daemon may round)."""


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "jog",
        help="move one finger to a target (absolute or relative), or jog interactively",
        description=argtypes.paragraph(
            "Give FINGER (0, 1 or 2) a new target.  Absolute: --alpha DEG --phi "
            "DEG (alpha: tilt from straight, phi: direction of the tilt).  Relative: --dx DEG "
            "--dy DEG in the tilt plane (x = alpha cos phi, y = alpha sin phi) from the finger's "
            "current target.  The gripper must be enabled; a target outside the envelope "
            "(reference.max_alpha_deg) is refused.  With --interactive: the terminal jog mode "
            "(arrow keys; see docs/gripperctl.md)."
        ),
        epilog="examples:\n"
        "  gripperctl jog 1 --alpha 20 --phi 60\n"
        "  gripperctl jog 0 --dx 2 --dy 0                  # 2 deg along x from its target\n"
        "  gripperctl jog 2 --alpha 15 --phi -30 --wait --timeout 5 --tolerance 0.5\n"
        "  gripperctl jog --interactive                    # arrows, 0-2, +/-, space, q\n"
        "\n"
        "--wait exits 0 once settled, 5 when --timeout passes first, 1 on a fault.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "finger", type=argtypes.finger, nargs="?", metavar="FINGER", help="finger 0, 1 or 2"
    )
    p.add_argument("--alpha", type=argtypes.degrees, metavar="DEG", help="absolute target alpha")
    p.add_argument("--phi", type=argtypes.degrees, metavar="DEG", help="absolute target phi")
    p.add_argument("--dx", type=argtypes.degrees, metavar="DEG", help="relative move along x")
    p.add_argument("--dy", type=argtypes.degrees, metavar="DEG", help="relative move along y")
    p.add_argument(
        "--wait", action="store_true", help="block until the finger has settled on the target"
    )
    p.add_argument(
        "--timeout",
        dest="wait_timeout",
        type=argtypes.seconds,
        default=10.0,
        metavar="S",
        help="with --wait: give up after S seconds, exit code 5 (default 10)",
    )
    p.add_argument(
        "--tolerance",
        type=argtypes.positive_degrees,
        default=None,
        metavar="DEG",
        help="with --wait: settled once the measured pose and the reference are within DEG "
        "of the target (default: the daemon's 'settled', daemon.settled_tolerance_deg)",
    )
    p.add_argument(
        "--interval",
        type=argtypes.seconds,
        default=0.1,
        metavar="S",
        help="with --wait: seconds between two status polls (default 0.1); "
        "with --interactive: between two status-line updates (default 0.1)",
    )
    p.add_argument(
        "-i",
        "--interactive",
        action="store_true",
        help="terminal jog mode: FINGER (optional) is the one selected first",
    )
    p.add_argument(
        "--step",
        type=argtypes.positive_degrees,
        default=1.0,
        metavar="DEG",
        help="with --interactive: the first step of an arrow key (default 1 deg)",
    )
    p.set_defaults(handler=handle)


def jog_request(args: argparse.Namespace) -> dict[str, Any]:
    """The ``jog`` request of the arguments, or ``UsageError`` for an invalid combination."""
    absolute = (args.alpha, args.phi)
    relative = (args.dx, args.dy)
    if args.finger is None:
        raise UsageError("jog: give FINGER (0, 1 or 2), e.g. gripperctl jog 1 --alpha 20 --phi 60")
    given_abs = [v is not None for v in absolute]
    given_rel = [v is not None for v in relative]
    if any(given_abs) and any(given_rel):
        raise UsageError("jog: give either --alpha and --phi, or --dx and --dy, not both")
    if any(given_abs):
        if not all(given_abs):
            raise UsageError("jog: --alpha and --phi go together (absolute target)")
        return {"cmd": "jog", "finger": args.finger, "alpha_deg": args.alpha, "phi_deg": args.phi}
    if any(given_rel):
        if not all(given_rel):
            raise UsageError("jog: --dx and --dy go together (relative move; use 0 for none)")
        return {"cmd": "jog", "finger": args.finger, "dx_deg": args.dx, "dy_deg": args.dy}
    raise UsageError("jog: give a target: --alpha DEG --phi DEG, or --dx DEG --dy DEG")


def handle(args: argparse.Namespace, ctx: Context) -> int:
    if args.interactive:
        if any(v is not None for v in (args.alpha, args.phi, args.dx, args.dy)) or args.wait:
            raise UsageError("jog --interactive takes no target and no --wait")
        from gripperd.gripperctl.interactive import run_interactive  # noqa: PLC0415 - termios

        return run_interactive(
            ctx, first_finger=args.finger or 0, step_deg=args.step, interval_s=args.interval
        )
    request = jog_request(args)
    finger = int(request.pop("finger"))
    del request["cmd"]
    with ctx.client() as client:
        reply = client.jog(finger, **request)
        ctx.print(f"finger {finger}: target {pose_text(reply.target)}")
        if not args.wait:
            return EXIT_OK
        status = wait_settled(
            client, finger, reply, args.wait_timeout, args.tolerance, args.interval
        )
    f = status.fingers[finger]
    ctx.print(f"finger {finger}: settled at {pose_text(f.measured)} (error {num(f.error_deg)} deg)")
    return EXIT_OK


def wait_settled(
    client: ControlClient,
    finger: int,
    jog_reply: JogReply,
    timeout_s: float,
    tolerance_deg: float | None,
    interval_s: float,
) -> StatusReply:
    """Poll ``status`` until ``finger`` is settled on the target of ``jog_reply``.

    Returns the status reply that showed it settled.  Raises ``WaitTimeoutError`` after
    ``timeout_s`` seconds, ``CtlError`` (exit 1) on a fault, a disable or another target.
    The first poll is one ``interval_s`` after the jog, so it never sees a tick from before.
    """
    ours = pose_xy(jog_reply.target)
    deadline = time.monotonic() + timeout_s
    while True:
        time.sleep(min(interval_s, max(0.0, deadline - time.monotonic())))
        status = client.status()
        if status.state is DaemonState.FAULT:
            raise CtlError(
                f"finger {finger} will not settle: gripperd is in fault "
                f"({fault_text(status.fault)})"
            )
        if status.state is not DaemonState.ENABLED:
            raise CtlError(f"finger {finger} will not settle: gripperd is {status.state} now")
        f = status.fingers[finger]
        target = pose_xy(f.target)
        if ours is not None and target is not None and distance_deg(ours, target) > SAME_TARGET_DEG:
            raise CtlError(
                f"finger {finger} was given another target while waiting "
                f"({pose_text(f.target)}; by another client?)"
            )
        if _settled(f, tolerance_deg):
            return status
        if time.monotonic() >= deadline:
            raise WaitTimeoutError(
                f"finger {finger} did not settle within {timeout_s:g} s: error "
                f"{num(f.error_deg)} deg (at {pose_text(f.measured)}, target "
                f"{pose_text(f.target)})"
            )


def _settled(f: FingerStatus, tolerance_deg: float | None) -> bool:
    if tolerance_deg is None:
        return f.settled
    target = pose_xy(f.target)
    if target is None:
        return False
    for pose in (f.measured, f.ref):
        d = distance_at_most_deg(pose, target)
        if d is None or d > tolerance_deg:
            return False
    return True
