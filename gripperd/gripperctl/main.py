"""``gripperctl``: the operators' command line of a running gripperd (its control socket).

Subcommands (one module each): ``status``, ``enable``/``disable``/``estop``/``reset``
(``state``), ``jog`` (and ``jog --interactive``), ``record``, ``plot``.  Every failure a
person can meet prints one sentence on stderr and exits with a documented code
(``gripperd.gripperctl.errors``), never with a traceback.  Angles are in degrees, times in
seconds.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence

from gripperd import __version__
from gripperd.errors import GripperdError
from gripperd.gripperctl import argtypes, calibrate, jog, plotting, record, state, status
from gripperd.gripperctl.client import DEFAULT_TIMEOUT_S
from gripperd.gripperctl.context import Context
from gripperd.gripperctl.errors import (
    EXIT_CODES_HELP,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    CtlError,
)
from gripperd.gripperctl.paths import DEFAULT_SOCKET, ENV_SOCKET, INSTALLED_CONFIG

_SUBCOMMANDS = (status, state, jog, record, calibrate, plotting)

_EPILOG = f"""\
the socket: --socket PATH, else ${ENV_SOCKET}, else control_socket.path of --config FILE
or of {INSTALLED_CONFIG} (when it exists), else {DEFAULT_SOCKET}.

examples:
  gripperctl status
  gripperctl enable
  gripperctl jog 1 --alpha 20 --phi 60 --wait
  gripperctl jog 0 --dx -2 --dy 0
  gripperctl jog --interactive
  gripperctl record --seconds 2 step.csv && gripperctl plot step.csv -o step.png
  gripperctl estop
  gripperctl --socket /tmp/gripperd/ctl.sock status --json

{EXIT_CODES_HELP}

Each command has its own --help (gripperctl jog --help).  Manual: docs/gripperctl.md."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gripperctl",
        description=argtypes.paragraph(
            "Operator commands for a running gripperd: status, enable/disable, "
            "e-stop and reset, jog a finger (also interactively from the keyboard), record "
            "and plot.  Angles in degrees."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"gripperctl {__version__}")
    parser.add_argument(
        "--socket", metavar="PATH", default=None, help="gripperd's control socket (see below)"
    )
    parser.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="read control_socket.path from this gripperd configuration",
    )
    parser.add_argument(
        "--timeout",
        type=argtypes.seconds,
        default=DEFAULT_TIMEOUT_S,
        metavar="S",
        help=f"longest wait to connect and for each reply (default {DEFAULT_TIMEOUT_S:g} s)",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # Ctrl-C is how --watch and record end, even when the parent ignored SIGINT (a shell
    # script's background job inherits it ignored, and Python then leaves it so).
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    parser = build_parser()
    args = parser.parse_args(argv)
    ctx = Context(socket_arg=args.socket, config_arg=args.config, timeout_s=args.timeout)
    try:
        result: int = args.handler(args, ctx)
    except CtlError as exc:
        ctx.warn(str(exc))
        return exc.exit_code
    except GripperdError as exc:  # pragma: no cover - every ctl error is a CtlError
        ctx.warn(str(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:
        ctx.warn("interrupted")
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    return result


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
