"""``gripperd node``: run a software gripper node on the CAN bus of ``hal.can``.

The node runs the plant of the ``sim`` backend (``hal.sim``, ``finger``,
``control.rate_hz``) and answers gripperd's frames as the gripper's electronics do
(``hal.node``), so gripperd on ``can`` against it behaves like gripperd on ``sim``.
SIGINT and SIGTERM stop it cleanly: coils off, a last heartbeat, exit status 0.
"""

from __future__ import annotations

import argparse
import signal
from typing import Any

import structlog

from gripperd import compose
from gripperd.commands.config_options import add_config_options, load_from_args, source_of
from gripperd.errors import EXIT_CONFIG, EXIT_OK, GripperdError
from gripperd.logs import configure_logging
from gripperd.schema import GripperdConfig
from hal.can.config import budget_problems
from hal.can.protocol import LAYOUTS


class NodeConfigError(GripperdError):
    """The configuration cannot run a node (the rules of ``hal.can`` at the loop rate)."""

    exit_code = EXIT_CONFIG


def node_config_problems(config: GripperdConfig) -> list[tuple[str, str]]:
    """The ``hal.can`` rules the node needs, as ``(key, message)`` pairs.

    The schema checks them only for ``hal.backend: can``; the node runs ``hal.can``
    whatever the backend says, so it checks them itself (the same rules, so gripperd on
    ``can`` accepts every file the node accepts).
    """
    if config.hal.backend == "can":
        return []  # already checked when the file was loaded
    return budget_problems(config.hal.can, config.control.rate_hz)


def node_config_warnings(config: GripperdConfig) -> list[str]:
    """Node limits that sit inside gripperd's own (the node would trip first): not wrong,
    but the outer layer of a defence in depth belongs outside the inner one."""
    can_cfg, sup = config.hal.can, config.supervisor
    envelope_deg = config.reference.max_alpha_deg + sup.envelope_margin_deg
    warnings = []
    if can_cfg.node_max_alpha_deg < envelope_deg:
        warnings.append(
            f"hal.can.node_max_alpha_deg {can_cfg.node_max_alpha_deg:g} deg is inside "
            f"gripperd's envelope ({envelope_deg:g} deg): the node trips first"
        )
    if can_cfg.node_max_coil_on_s < sup.max_coil_on_s:
        warnings.append(
            f"hal.can.node_max_coil_on_s {can_cfg.node_max_coil_on_s:g} s is below "
            f"supervisor.max_coil_on_s ({sup.max_coil_on_s:g} s): the node trips first"
        )
    return warnings


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "node",
        help="run a software gripper node on the CAN bus (the simulated plant)",
        description="Run a software gripper node on the CAN bus of CONFIG (hal.can): the "
        "simulated plant of hal.sim answers SYNC with LVDT frames, applies COMMANDs, sends "
        "heartbeats, and drops its coils on a command timeout, a lost or faulted gripperd "
        "heartbeat or an e-stop; its own envelope, coil duty limit and foreign-sender check "
        "latch a fault (hal.can.node_max_alpha_deg, node_max_coil_on_s, sequence_max_errors).  "
        "SIGUSR1 presses its e-stop button (ESTOP latched until gripperd's reset).  "
        "SIGINT/SIGTERM stop it with every coil off.",
        epilog="Example: gripperd node --config config/vcan.yaml (the file gripperd run uses "
        "with hal.backend: can)",
    )
    add_config_options(p)
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # python-can costs ~0.1 s to import: only this subcommand pays for it.
    from hal.can.bus import open_bus  # noqa: PLC0415 - see above
    from hal.node.node import node_receive_ids, serve  # noqa: PLC0415 - see above

    config = load_from_args(args)
    problems = node_config_problems(config)
    if problems:
        raise NodeConfigError(
            "\n".join(f"{source_of(args, key)}: {key}: {msg}" for key, msg in problems)
        )
    configure_logging(config.log.level, config.log.format)
    log = structlog.get_logger("gripperd.node")
    for warning in node_config_warnings(config):
        log.warning("node_config", warning=warning)
    can_cfg = config.hal.can
    layout = LAYOUTS[can_cfg.layout]
    stop_requested = False
    button = [False]  # SIGUSR1: the node's e-stop button, taken by the serve loop

    def _stop(_signum: int, _frame: object) -> None:
        nonlocal stop_requested
        stop_requested = True

    def _press(_signum: int, _frame: object) -> None:
        button[0] = True

    def _pressed() -> bool:
        pressed, button[0] = button[0], False
        return pressed

    with open_bus(can_cfg, node_receive_ids(layout)) as bus:
        node = compose.node(config, bus.send)
        previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
        previous[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, _press)
        try:
            log.info(
                "node_started",
                interface=can_cfg.interface,
                channel=can_cfg.channel,
                layout=layout.name,
                rate_hz=config.control.rate_hz,
                config=str(args.config),
            )
            serve(
                node,
                bus,
                should_stop=lambda: stop_requested,
                estop_pressed=_pressed,
                duration_s=args.duration,
            )
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
    return EXIT_OK
