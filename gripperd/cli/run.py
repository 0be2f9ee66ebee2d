"""``gripperd run``: the daemon, in the foreground or under systemd (Type=notify).

It opens the backend, reads every finger's position, starts *disabled* (coils off) unless
``daemon.start_enabled``, serves the control socket (docs/control-protocol.md) and runs
the fixed-rate loop (``gripperd.daemon.service``).  SIGINT (Ctrl-C) and SIGTERM stop the
loop at the next tick; the backend is then closed, which commands every coil off.  An
error in the loop also ends with the coils off.  With ``--scenario`` the fingers follow a
scenario's timed targets (control enabled from the start); with ``--trace`` the measured
and reference poses and the coils of every tick are written to a CSV file.
"""

from __future__ import annotations

import argparse
import grp
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

import structlog

from gripperd.config.schema import GripperdConfig, load_config
from gripperd.control.gripper import GripperController
from gripperd.daemon.control_socket import ControlServer
from gripperd.daemon.realtime import apply_realtime, warn_refusals
from gripperd.daemon.recorder import Recording
from gripperd.daemon.sdnotify import Notifier, format_status
from gripperd.daemon.service import Daemon, rounded
from gripperd.daemon.supervisor import Supervisor
from gripperd.errors import GripperdError
from gripperd.fileio import atomic_open
from gripperd.logs import configure_logging
from gripperd.loop.fixed_rate import FixedRateLoop
from gripperd.sim.driver import ScenarioDriver
from gripperd.sim.scenario import Scenario, load_scenario
from gripperd.tick import ControlTick
from hal.base import HalError
from hal.registry import create_backend


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="run the control loop in the foreground (Ctrl-C stops it, coils off)",
        description="Run the fixed-rate control loop on the backend of CONFIG.  Fingers hold "
        "their measured pose (or follow --scenario).  SIGINT/SIGTERM stop it cleanly with "
        "every coil off.",
        epilog="Example: gripperd run --config config/sim.yaml --duration 10",
    )
    p.add_argument("--config", required=True, help="YAML configuration file")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--scenario", default=None, help="closed-loop scenario: timed targets")
    p.add_argument(
        "--trace",
        default=None,
        metavar="CSV",
        help="write every tick, with the columns of the control socket's record (needs --duration)",
    )
    p.set_defaults(handler=handle)


def _scenario_of(args: argparse.Namespace) -> Scenario | None:
    """The --scenario file, and the checks of the options that go with it."""
    scenario = load_scenario(args.scenario) if args.scenario else None
    if scenario is not None and scenario.mode != "closed_loop":
        raise GripperdError(f"{args.scenario}: gripperd run takes closed-loop scenarios only")
    if args.trace and args.duration is None:
        raise GripperdError("--trace needs --duration (the trace is kept in memory)")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise GripperdError(f"--duration must be > 0 seconds, got {args.duration}")
    return scenario


def _record_gid(config: GripperdConfig) -> int:
    """The group of recorded files: the control socket's (its operators), if any."""
    group = config.control_socket.group
    if not config.control_socket.enabled or group is None:
        return -1
    try:
        return grp.getgrnam(group).gr_gid
    except KeyError:
        return -1  # the control socket refuses to start and says so


def _daemon(
    config: GripperdConfig,
    scenario: Scenario | None,
    trace: Recording | None,
    notifier: Notifier,
) -> Daemon:
    """The daemon on the configured backend, with its supervisor and scenario."""
    backend = create_backend(config)
    controller = GripperController(config)
    tick = ControlTick(backend, controller, Supervisor.from_config(config))
    driver = ScenarioDriver(scenario, controller) if scenario is not None else None
    return Daemon(
        config,
        tick,
        notifier,
        driver=driver,
        trace=trace,
        # A scenario drives the targets: it needs control from the first tick.
        start_enabled=True if driver is not None else None,
        record_gid=_record_gid(config),
    )


def _serve(
    daemon: Daemon,
    loop: FixedRateLoop,
    server: ControlServer | None,
    notifier: Notifier,
    config_path: str,
    max_ticks: int | None,
) -> None:
    """Socket, backend, first positions, real-time set-up, READY, then the loop."""
    config = daemon.config
    log = structlog.get_logger("gripperd.run")
    tick = daemon.tick
    # First the socket: a wrong group or path is found before the hardware is touched.
    if server is not None:
        server.start()
    try:
        with tick.backend:
            tick.start()
            if daemon.driver is not None:
                daemon.driver.start()
            daemon.started()
            # After start-up allocations and threads, before the first tick.
            warn_refusals(apply_realtime(config.realtime), log)
            log.info(
                "started",
                backend=config.hal.backend,
                rate_hz=config.control.rate_hz,
                config=config_path,
                state=str(daemon.state),
                socket=server.path if server is not None else None,
            )
            # READY only now: the link is up, every finger's position has been read and
            # the control socket answers.
            notifier.ready(format_status(str(daemon.state), rate_hz=config.control.rate_hz))
            loop.run(max_ticks)
        # Leaving `with backend` has commanded every coil off.
    finally:
        daemon.stopped()
        if server is not None:
            server.close()


def handle(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    scenario = _scenario_of(args)
    configure_logging(config.log.level, config.log.format)
    log = structlog.get_logger("gripperd.run")
    # The trace is a recording of the whole run (the `record` command's columns).
    trace = (
        Recording(Path(args.trace), args.duration, config.control.period_s) if args.trace else None
    )
    notifier = Notifier.from_environment(unset_environment=True)  # a no-op outside systemd
    daemon = _daemon(config, scenario, trace, notifier)
    loop = FixedRateLoop.from_config(config.control.period_s, daemon, config.loop)
    daemon.loop = loop
    server = (
        ControlServer(config.control_socket, daemon.handle)
        if config.control_socket.enabled
        else None
    )
    # The busy-waiting loop holds the GIL; the socket's server thread gets it within this
    # (gripperd/daemon/control_socket.py), and can delay a tick by about as much: a tenth
    # of the period, at most 100 us (bench/bench_daemon.py measures what a client costs).
    sys.setswitchinterval(min(100e-6, max(20e-6, config.control.period_s / 10)))

    def _stop(_signum: int, _frame: object) -> None:
        loop.request_stop()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    max_ticks = None if args.duration is None else round(args.duration * config.control.rate_hz)
    status = 0
    t0 = time.monotonic()
    try:
        _serve(daemon, loop, server, notifier, str(args.config), max_ticks)
    except HalError as exc:
        log.error("fault", error=str(exc), code=getattr(exc, "code", type(exc).__name__))
        status = 1
    except GripperdError:
        raise  # a user's mistake (the socket's group, its path): a message, exit 2
    except Exception as exc:
        # `with backend` has already commanded every coil off on the way out.
        log.exception("loop_exception", error=repr(exc), coils="off")
        status = 1
    finally:
        notifier.stopping("coils off")
        for s, h in previous.items():
            signal.signal(s, h)
    log.info(
        "stopped", coils="off", seconds=round(time.monotonic() - t0, 3), **rounded(loop.figures())
    )
    if trace is not None:
        with atomic_open(trace.path) as out:
            trace.write_csv(out)
    return status
