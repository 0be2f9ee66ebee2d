"""``gripperd``: the daemon's command line.

Subcommands (one module each): ``run`` (the daemon: the real-time loop and the control
socket), ``node`` (a software gripper node on the CAN bus), ``simulate`` (batch
simulation), ``sweep`` (batch simulations over a grid of values and seeds),
``identify`` (the plant's figures from a recording), ``check-config`` (validate a file
and print what it would run) and ``latency-test`` (measure the machine's wake-up
lateness and the highest safe rate).  A user's mistake
prints one clear message per problem, never a traceback, and exits with the status of
its kind (``gripperd.errors``): 78 for a configuration or scenario file that cannot run,
2 for a usage error.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from gripperd import __version__
from gripperd.commands import check_config, identify, latency_test, node, run, simulate, sweep
from gripperd.errors import EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, EXIT_USAGE, GripperdError
from hal.hot_path import HOT_PATH

__all__ = ["EXIT_CONFIG", "EXIT_FAILURE", "EXIT_OK", "EXIT_USAGE", "build_parser", "main"]

_SUBCOMMANDS = (run, node, simulate, sweep, identify, check_config, latency_test)

EXIT_CODES_HELP = f"""exit status:
  {EXIT_OK}   done (run: stopped by SIGTERM/SIGINT with the coils off)
  {EXIT_FAILURE}   failed while running (e.g. the backend or the bus; simulate: the
       supervisor latched a fault; sweep: a run failed with an error)
  {EXIT_USAGE}   usage error: a bad option or argument
  {EXIT_CONFIG}  configuration or scenario file that cannot run (EX_CONFIG; systemd's
       RestartPreventExitStatus=78 does not restart it)
  130 interrupted (Ctrl-C)"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gripperd",
        description="Sliding-mode simplex controller of an underwater three-fingered gripper.",
        epilog="Example: gripperd simulate --config config/sim.yaml "
        "--scenario config/scenarios/step.yaml --out out/step\n\n" + EXIT_CODES_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"gripperd {__version__}, hot path {HOT_PATH.describe()}",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in _SUBCOMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result: int = args.handler(args)
    except GripperdError as exc:
        print(exc, file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into `head` and the like: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    return result


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
