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

from gripperd.config.schema import load_config
from gripperd.logs import configure_logging
from hal.can.protocol import LAYOUTS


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
    p.add_argument("--config", required=True, help="YAML configuration file")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    # python-can costs ~0.1 s to import: only this subcommand pays for it.
    from hal.can.bus import open_bus  # noqa: PLC0415 - see above
    from hal.node.node import (  # noqa: PLC0415 - see above
        GripperNode,
        NodeConfigError,
        node_config_problems,
        node_config_warnings,
        node_receive_ids,
        serve,
    )

    config = load_config(args.config)
    problems = node_config_problems(config)
    if problems:
        raise NodeConfigError("\n".join(f"{args.config}: {key}: {msg}" for key, msg in problems))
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
        node = GripperNode.from_config(config, bus.send)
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
    return 0
