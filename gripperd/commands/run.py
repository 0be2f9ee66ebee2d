"""``gripperd run``: the daemon, in the foreground or under systemd (Type=notify).

It forks the control process first (the control socket, status, recordings:
``gripperd.daemon.control_process``), then opens the backend, reads every finger's
position, starts *disabled* (coils off) unless ``daemon.start_enabled``, and runs the
fixed-rate loop (``gripperd.daemon.service``) in a process of its own.  Every signal ends
with the coils off (``gripperd.daemon.signals``); so does an error in the loop.  With
``--scenario`` the fingers follow a scenario's timed targets (control enabled from the
start); with ``--trace`` every tick is written to a CSV file.  docs/daemon.md.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import Any

import structlog

from gripperd import compose
from gripperd.calibration.store import CalibrationStore
from gripperd.commands.config_options import (
    add_config_options,
    config_digest,
    load_from_args,
    settings_text,
)
from gripperd.daemon.channel import ChannelEnd
from gripperd.daemon.config import DaemonSetup
from gripperd.daemon.control_process import ControlProcess
from gripperd.daemon.realtime import apply_realtime, warn_refusals
from gripperd.daemon.recorder import RecordBuffer, write_csv
from gripperd.daemon.sdnotify import Notifier, format_status
from gripperd.daemon.service import Daemon
from gripperd.daemon.shared import SharedRegion
from gripperd.daemon.signals import SignalPolicy, StopRequested
from gripperd.daemon.status import rounded
from gripperd.errors import EXIT_FAILURE, EXIT_OK, GripperdError
from gripperd.fileio import atomic_open
from gripperd.logs import configure_logging
from gripperd.loop.fixed_rate import FixedRateLoop
from gripperd.loop.tick import ControlTick
from gripperd.scenario.driver import ScenarioDriver
from gripperd.scenario.format import Scenario, load_scenario
from gripperd.schema import GripperdConfig
from hal.errors import HalError
from hal.hot_path import HOT_PATH


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="run the control loop in the foreground (Ctrl-C stops it, coils off)",
        description="Run the fixed-rate control loop on the backend of CONFIG.  Fingers hold "
        "their measured pose (or follow --scenario).  SIGINT/SIGTERM stop it cleanly with "
        "every coil off.",
        epilog="Example: gripperd run --config config/sim.yaml --duration 10",
    )
    add_config_options(p)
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


def record_ticks(config: GripperdConfig) -> int:
    """The longest recording [ticks]: the shared buffer is this long."""
    return math.ceil(config.record.max_seconds * config.control.rate_hz)


def _daemon(
    config: GripperdConfig,
    scenario: Scenario | None,
    trace: RecordBuffer | None,
    notifier: Notifier,
    shared: SharedRegion,
    channel: ChannelEnd | None,
    setup: DaemonSetup | None = None,
    uncalibrated: GripperdConfig | None = None,
) -> Daemon:
    """The daemon on the configured backend, with its supervisor and scenario (and
    ``setup``: the daemon's, with its calibration store).  ``uncalibrated``: the
    configuration the backend is built from (a calibration tells the controller about
    the gripper; it does not change the gripper, simulated or not)."""
    backend = compose.backend(config if uncalibrated is None else uncalibrated)
    controller = compose.controller(config)
    tick = ControlTick(
        backend, controller, compose.supervisor(config), time.monotonic, compose.channels(config)
    )
    driver = ScenarioDriver(scenario, controller) if scenario is not None else None
    return Daemon(
        compose.daemon_setup(config) if setup is None else setup,
        tick,
        notifier,
        shared,
        channel,
        driver=driver,
        trace=trace,
        # A scenario drives the targets: it needs control from the first tick.
        start_enabled=True if driver is not None else None,
    )


def _run_loop(
    config: GripperdConfig,
    daemon: Daemon,
    loop: FixedRateLoop,
    signals: SignalPolicy,
    notifier: Notifier,
    config_path: str,
    settings: list[str],
    max_ticks: int | None,
) -> None:
    """Backend, first positions, real-time set-up, READY, then the loop."""
    log = structlog.get_logger("gripperd.run")
    tick = daemon.tick
    with tick.backend:
        tick.start()
        if daemon.driver is not None:
            daemon.driver.start()
        daemon.started()
        # After start-up allocations, before the first tick; this process only (the
        # control process keeps its own scheduling and memory).
        warn_refusals(apply_realtime(config.realtime), log)
        log.info(
            "started",
            backend=config.hal.backend,
            rate_hz=config.control.rate_hz,
            hot_path=HOT_PATH.describe(),
            config=config_path,
            settings=settings,  # the command line's --set, on top of the file
            state=str(daemon.state),
            socket=config.control_socket.path if config.control_socket.enabled else None,
        )
        # READY only now: the link is up, every finger's position has been read and
        # the control socket answers.
        notifier.ready(format_status(str(daemon.state), rate_hz=config.control.rate_hz))
        signals.running()
        loop.run(max_ticks)
        signals.stopping()
    # Leaving `with backend` has commanded every coil off.


def handle(args: argparse.Namespace) -> int:
    uncalibrated = load_from_args(args)
    config, calibration = compose.calibrated(uncalibrated, config_digest(args))
    scenario = _scenario_of(args)
    configure_logging(config.log.level, config.log.format)
    signals = SignalPolicy()
    signals.install()
    # The handlers stay until the process exits: a stop signal on the way out (while the
    # control process writes its recording, say) is ignored, not a kill by default action.
    try:
        return _Run(config, calibration, args, scenario, signals, uncalibrated).run()
    finally:
        signals.ignore_from_now()  # and through the interpreter's finalisation


class _Run:
    """One ``gripperd run``: its processes, its loop and the order they stop in."""

    def __init__(
        self,
        config: GripperdConfig,
        calibration: CalibrationStore,
        args: argparse.Namespace,
        scenario: Scenario | None,
        signals: SignalPolicy,
        uncalibrated: GripperdConfig,
    ) -> None:
        self.config = config
        self.uncalibrated = uncalibrated
        self.setup = compose.daemon_setup(config, calibration)
        self.args = args
        self.scenario = scenario
        self.signals = signals
        self.log = structlog.get_logger("gripperd.run")
        # The trace is a recording of the whole run (the `record` command's columns).
        rate = config.control.rate_hz
        self.trace = RecordBuffer(math.ceil(args.duration * rate)) if args.trace else None
        self.notifier = Notifier.from_environment(unset_environment=True)  # no-op outside systemd
        self.shared = SharedRegion(config.loop.stats_window, record_ticks(config))
        self.control: ControlProcess | None = None
        self.daemon: Daemon | None = None
        self.loop: FixedRateLoop | None = None

    def run(self) -> int:
        log = self.log
        t0 = time.monotonic()
        status = 0
        try:
            status = self._start_and_loop()
        except StopRequested as stop:
            log.info("start_abandoned", signal=stop.signal_name, coils="off")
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
            self._stop_everything()
        figures = rounded(self.loop.figures()) if self.loop is not None else {}
        log.info(
            "stopped",
            coils="off",
            seconds=round(time.monotonic() - t0, 3),
            signal=self.signals.stop_signal,
            **figures,
        )
        if self.trace is not None:
            with atomic_open(Path(self.args.trace)) as out:
                write_csv(self.trace.values(), out)
        return status

    def _start_and_loop(self) -> int:
        config, shared = self.config, self.shared
        # First the control process and its socket, while this process is a single
        # thread: a wrong group or path is found before the hardware is touched.
        if config.control_socket.enabled:
            self.control = ControlProcess.spawn(self.setup, shared)
        channel = self.control.channel if self.control is not None else None
        daemon = self.daemon = _daemon(
            config,
            self.scenario,
            self.trace,
            self.notifier,
            shared,
            channel,
            self.setup,
            self.uncalibrated,
        )
        loop = self.loop = FixedRateLoop.from_config(
            config.control.period_s,
            daemon,
            config.loop,
            shared_stats=(shared.lateness, shared.compute),
        )
        daemon.loop = loop
        self.signals.attach(daemon, loop)
        max_ticks = (
            None
            if self.args.duration is None
            else round(self.args.duration * config.control.rate_hz)
        )
        _run_loop(
            config,
            daemon,
            loop,
            self.signals,
            self.notifier,
            str(self.args.config),
            settings_text(self.args),
            max_ticks,
        )
        return EXIT_FAILURE if daemon.failure is not None else EXIT_OK

    def _stop_everything(self) -> None:
        """Coils are off by now; hand the recording over, let the control process finish."""
        self.signals.stopping()
        if self.daemon is not None:
            self.daemon.stopped()  # the recording under way is handed over, then "shutdown"
        elif self.control is not None:
            self.control.channel.send({"event": "shutdown"})
        self.notifier.stopping("coils off")
        if self.control is not None:
            if self.daemon is not None and self.daemon.failure is not None:
                self.control.kill()  # gone or hung: nothing to wait for
            else:
                self.control.finish()
