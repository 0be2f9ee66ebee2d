"""``gripperctl status``: the daemon's state, fault, fingers, loop figures and the backend's
diagnostics, once or live."""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from gripperd.gripperctl import argtypes
from gripperd.gripperctl.client import typed
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import EXIT_OK
from gripperd.gripperctl.render import status_table
from gripperd.protocol.replies import StatusReply

_CLEAR = "\x1b[H\x1b[J"


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "status",
        help="show state, fault, per-finger pose/reference/target/coil, loop figures, diagnostics",
        description=argtypes.paragraph(
            "Ask gripperd for its status: state (disabled, enabled, fault), the "
            "latched fault with its message, per finger the measured pose, the reference, the "
            "target and the coil fired at the last tick, the loop figures, the recording, and "
            "the backend's diagnostics (over CAN: bus state, node state and fault, the "
            "counters that are not zero; --json has them all).  Angles in degrees."
        ),
        epilog="examples:\n"
        "  gripperctl status\n"
        "  gripperctl status --json | jq .fingers[1]\n"
        "  gripperctl status --watch --interval 0.5      # Ctrl-C to stop\n"
        "  gripperctl status --watch --json --count 10   # 10 JSON lines, one per second",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--json", action="store_true", help="print the daemon's reply as JSON (one line each)"
    )
    p.add_argument("--watch", action="store_true", help="repeat until Ctrl-C (or --count)")
    p.add_argument(
        "--interval",
        type=argtypes.seconds,
        default=1.0,
        metavar="S",
        help="seconds between two updates with --watch (default 1)",
    )
    p.add_argument(
        "--count",
        type=argtypes.count,
        default=None,
        metavar="N",
        help="stop after N updates (implies --watch)",
    )
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace, ctx: Context) -> int:
    watch = args.watch or args.count is not None
    count: int | None = args.count if watch else 1
    clear = watch and not args.json and ctx.out.isatty()
    n = 0
    with ctx.client() as client:
        try:
            while count is None or n < count:
                if n:
                    time.sleep(args.interval)
                reply = client.command_again("status")
                status = typed(StatusReply, "status", reply)  # checked, also for --json
                n += 1
                if args.json:
                    ctx.print(json.dumps(reply, separators=(",", ":")))
                    continue
                if clear:
                    ctx.out.write(_CLEAR)
                elif n > 1:
                    ctx.print()
                ctx.print(status_table(status))
        except KeyboardInterrupt:
            if not watch:
                raise
    return EXIT_OK
