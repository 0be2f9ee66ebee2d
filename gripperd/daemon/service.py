"""The daemon: its states, the operators' commands, and the tick the fixed-rate loop runs.

States (``DaemonState``, docs/control-protocol.md): ``starting`` until the backend is open
and every finger's position has been read; then ``disabled`` (positions read, estimators
running, coils off) or, with ``daemon.start_enabled``, ``enabled`` (control active);
``fault`` whenever the supervisor has latched a fault (coils off) until a ``reset``
succeeds, which always lands in ``disabled``; ``shutdown`` once the loop has stopped.

Threads.  Everything that touches the controller, the supervisor or the backend runs in
the loop thread: the control socket's server thread only checks a request's arguments,
builds the status reply from values the loop has published (plain attribute reads), and
hands every other command to the loop through a ``LoopMailbox``, which the tick drains
before it reads.  A recording is allocated by the server thread, filled by the loop with
plain float stores, and written to disk by the ``RecordWriter`` thread.  Nothing in the
tick blocks, allocates per tick or logs, except on an event (a state change, a command).
"""

from __future__ import annotations

import contextlib
import math
import time
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import structlog

from gripperd.control.gripper import TargetError
from gripperd.daemon.control_socket import (
    CommandError,
    CommandTable,
    LoopMailbox,
    Reply,
    Request,
    error_reply,
)
from gripperd.daemon.recorder import Recording, RecordWriter, check_name, default_name
from gripperd.daemon.sdnotify import Notifier, WatchdogGate, format_status
from gripperd.daemon.supervisor import Fault
from gripperd.model.kinematics import polar_from_tilt, tip_direction_from_tilt
from hal.base import N_FINGERS, HalError

if TYPE_CHECKING:
    from gripperd.config.schema import GripperdConfig
    from gripperd.control.finger import FingerController
    from gripperd.loop.fixed_rate import FixedRateLoop
    from gripperd.sim.driver import ScenarioDriver
    from gripperd.tick import ControlTick


#: How old the percentiles in a ``status`` reply may be [s] (counters are always fresh).
_FIGURES_MAX_AGE_S: Final = 0.25


class DaemonState(StrEnum):
    """What an operator sees: ``status``'s ``state`` and systemd's STATUS= line."""

    STARTING = "starting"
    DISABLED = "disabled"
    ENABLED = "enabled"
    FAULT = "fault"
    SHUTDOWN = "shutdown"


#: The commands of the control socket, with their arguments (docs/control-protocol.md).
_COMMANDS: Final[dict[str, tuple[dict[str, Any], dict[str, Any]]]] = {
    "status": ({}, {}),
    "enable": ({}, {}),
    "disable": ({}, {}),
    "estop": ({}, {}),
    "reset": ({}, {}),
    "jog": (
        {"finger": int},
        {"alpha_deg": float, "phi_deg": float, "dx_deg": float, "dy_deg": float},
    ),
    "record": ({"seconds": float}, {"name": str}),
}


def command_table() -> CommandTable:
    """The table that checks every request's command and arguments (the server thread)."""
    table = CommandTable()
    for name, (required, optional) in _COMMANDS.items():
        table.add(name, required=required, optional=optional)
    return table


def _polar_deg(p1: float, p2: float) -> tuple[float, float]:
    """``(alpha, phi)`` [deg] of a tilt vector; phi in (-180, 180], 0 at the centre."""
    alpha, phi = polar_from_tilt(p1, p2)
    phi_deg = math.degrees(phi)
    return (math.degrees(alpha), phi_deg + 360.0 if phi_deg <= -180.0 else phi_deg)


def _plane_deg(p1: float, p2: float) -> tuple[float, float]:
    """``(x, y) = alpha (cos phi, sin phi)`` [deg]: the tilt plane, continuous at the centre."""
    r = math.hypot(p1, p2)
    if r == 0.0:
        return (0.0, 0.0)
    alpha = math.degrees(polar_from_tilt(p1, p2)[0])
    return (alpha * p1 / r, alpha * p2 / r)


def _tip_angle_deg(p1: float, p2: float, q1: float, q2: float) -> float:
    """Angle [deg] between the finger directions of two tilt vectors."""
    ux, uy, uz = tip_direction_from_tilt(p1, p2)
    vx, vy, vz = tip_direction_from_tilt(q1, q2)
    cross = math.sqrt(
        (uy * vz - uz * vy) ** 2 + (uz * vx - ux * vz) ** 2 + (ux * vy - uy * vx) ** 2
    )
    return math.degrees(math.atan2(cross, ux * vx + uy * vy + uz * vz))


class Daemon:
    """The loop's tick (``__call__``), the commands it applies, and the status it shows."""

    def __init__(
        self,
        config: GripperdConfig,
        tick: ControlTick,
        notifier: Notifier,
        *,
        driver: ScenarioDriver | None = None,
        trace: Recording | None = None,
        start_enabled: bool | None = None,
        record_gid: int = -1,
    ) -> None:
        self.config = config
        self.tick = tick
        self._tick = tick
        self._controller = tick.controller
        self._fingers: tuple[FingerController, ...] = tick.controller.fingers
        self._sup = tick.supervisor
        self._backend = tick.backend
        self._notifier = notifier
        self.driver = driver
        self._trace = trace
        self._dt = config.control.period_s
        self._start_enabled = (
            config.daemon.start_enabled if start_enabled is None else start_enabled
        )
        self._status_every = round(config.log.status_interval_s * config.control.rate_hz)
        self._reset_timeout_s = config.daemon.reset_timeout_s
        self._settled_deg = config.daemon.settled_tolerance_deg
        self._log = structlog.get_logger("gripperd.daemon")
        self.mailbox = LoopMailbox(max_per_tick=config.daemon.commands_per_tick)
        self.table = command_table()
        self.writer = RecordWriter(config.record.file_mode, record_gid)
        self._record_dir = Path(config.record.directory)
        self._recording: Recording | None = None
        # Pinged only from this loop's own progress: a stalled loop stops the pings.
        # A latched fault does NOT stop them: a restart would lose the latch.
        self._watchdog = WatchdogGate(notifier)
        self.loop: FixedRateLoop | None = None
        self.state = DaemonState.STARTING
        self.executed = 0
        self._t_start = time.monotonic()
        self._overruns_logged = 0
        self._next_overrun_log = 0
        self._figures: dict[str, float | int | None] | None = None
        self._figures_at = 0.0

    # -- lifecycle (loop thread) --------------------------------------------------------------
    def started(self) -> None:
        """The backend is open and the first positions are read: leave ``starting``."""
        self.writer.start()
        self._t_start = time.monotonic()
        self._set_state(DaemonState.ENABLED if self._start_enabled else DaemonState.DISABLED)

    def stopped(self) -> None:
        """The loop has stopped (the backend is being closed: coils off)."""
        if self._recording is not None:  # keep what was recorded: no lost data
            self.writer.submit(self._recording)
            self._recording = None
        self._set_state(DaemonState.SHUTDOWN)
        self.writer.close()

    def _set_state(self, state: DaemonState, **why: Any) -> None:
        if state is self.state:
            return
        previous = self.state
        self.state = state
        self._tick.enabled = state is DaemonState.ENABLED
        self._log.info("state", state=str(state), previous=str(previous), **why)
        if previous is not DaemonState.STARTING:  # READY=1 carries the first state
            self._notifier.status(format_status(str(state), rate_hz=self.config.control.rate_hz))

    # -- the tick (loop thread) ---------------------------------------------------------------
    def __call__(self, k: int, deadline_s: float) -> bool:
        mailbox = self.mailbox
        if mailbox:
            mailbox.drain(self.apply)
        sup = self._sup
        sup.check_overrun(k)
        # Controller time: executed ticks times the period.  The reference, the estimators
        # and a tick-driven plant (sim, the CAN node) all advance one period per executed
        # tick, so after skipped deadlines a scenario stays in step with them.
        t = self.executed * self._dt
        self.executed += 1
        tick = self._tick
        if self.driver is not None and self.state is DaemonState.ENABLED:
            self.driver.apply(t, tick.command)
        keep = tick(k, deadline_s)
        if sup.fault is not None and self.state is not DaemonState.FAULT:
            self._fault_latched()
        recording = self._recording
        if recording is not None and recording.add(self._fingers, tick.command.coil, tick.enabled):
            self._recording = None
            self.writer.submit(recording)
        trace = self._trace
        if trace is not None and not trace.full:
            trace.add(self._fingers, tick.command.coil, tick.enabled)
        self._watchdog.tick(keep)
        every = self._status_every
        if every and k and self.executed % every == 0:
            self._status_event()
        loop = self.loop
        if (
            loop is not None
            and loop.overruns != self._overruns_logged
            and self.executed >= self._next_overrun_log
        ):
            self._overrun_event(loop)
        return keep

    def _overrun_event(self, loop: FixedRateLoop) -> None:
        """At most one event a second, however many overruns: an event, never per tick."""
        self._log.warning(
            "overruns",
            new=loop.overruns - self._overruns_logged,
            total=loop.overruns,
            skipped=loop.skipped,
        )
        self._overruns_logged = loop.overruns
        self._next_overrun_log = self.executed + round(self.config.control.rate_hz)

    def _fault_latched(self) -> None:
        sup = self._sup
        self._tick.command.all_off()  # belt and braces: the supervisor forced them off
        self._log.error("fault", code=str(sup.fault), error=sup.message, coils="off")
        self._set_state(DaemonState.FAULT, code=str(sup.fault))
        self._backend.report_fault(str(sup.fault), estop=sup.fault is Fault.ESTOP)

    def _status_event(self) -> None:
        loop = self.loop
        if loop is None:
            return
        figures = rounded(loop.figures())
        self._log.info("status", state=str(self.state), **figures)
        self._notifier.status(format_status(str(self.state), **figures))

    # -- commands (loop thread, from the mailbox) ---------------------------------------------
    def apply(self, request: Request) -> Reply | None:
        """Apply one checked request; None: not yet (a reset waiting for its cause to go)."""
        cmd = request["cmd"]
        try:
            if cmd == "enable":
                return self._enable()
            if cmd == "disable":
                return self._disable()
            if cmd == "estop":
                return self._estop()
            if cmd == "reset":
                return self._reset(request)
            if cmd == "jog":
                return self._jog(request)
            if cmd == "record":
                return self._start_recording(request["_recording"])
        except CommandError as exc:
            return error_reply(str(exc))
        return error_reply(f"internal error: {cmd!r} is not a loop command")

    def _fault_text(self) -> str:
        sup = self._sup
        return f"in fault ({sup.fault}: {sup.message})"

    def _enable(self) -> Reply:
        if self._sup.fault is not None:
            raise CommandError(f"{self._fault_text()}: reset first")
        if self.state is not DaemonState.ENABLED:
            # Hold the pose the fingers are in: nothing moves until a jog.
            self._controller.reset(self._tick.measurement)
            self._set_state(DaemonState.ENABLED, by="command")
        return {"state": str(self.state)}

    def _disable(self) -> Reply:
        if self.state is DaemonState.ENABLED:
            self._set_state(DaemonState.DISABLED, by="command")
        return {"state": str(self.state)}

    def _estop(self) -> Reply:
        self._sup.estop("e-stop from the control socket")
        self._tick.command.all_off()
        with contextlib.suppress(HalError):  # can: the node latches it too
            self._backend.estop()
        if self.state is not DaemonState.FAULT:
            self._fault_latched()
        return {"state": str(self.state)}

    def _reset(self, request: Request) -> Reply | None:
        sup = self._sup
        if sup.fault is None:
            return {"state": str(self.state)}
        deadline = request.get("_deadline")
        if deadline is None:  # the first attempt: the operator's reset edge
            sup.release_estop()
            with contextlib.suppress(HalError):
                self._backend.clear_estop()
            # Wall time, not ticks: with the link down every tick waits for a read timeout.
            deadline = request["_deadline"] = time.monotonic() + self._reset_timeout_s
        fault, message = str(sup.fault), sup.message
        if sup.reset():
            self._backend.report_fault(None)
            self._log.info("fault_reset", code=fault, error=message)
            self._set_state(DaemonState.DISABLED, by="reset")
            return {"state": str(self.state)}
        if time.monotonic() < deadline:
            return None  # try again next tick: e.g. the node's answer to ESTOP CLEAR
        held = ", ".join(sup.causes())
        return {
            "ok": False,
            "error": f"cannot reset: the cause is still present ({held}); "
            f"latched fault {fault}: {message}",
            "state": str(self.state),
        }

    def _jog(self, request: Request) -> Reply:
        finger = request["finger"]
        given = {k for k in ("alpha_deg", "phi_deg", "dx_deg", "dy_deg") if k in request}
        absolute = given == {"alpha_deg", "phi_deg"}
        if not absolute and given != {"dx_deg", "dy_deg"}:
            raise CommandError("jog: give alpha_deg and phi_deg, or dx_deg and dy_deg")
        if not 0 <= finger < N_FINGERS:
            raise CommandError(f"jog: finger must be 0..{N_FINGERS - 1}, got {finger}")
        if absolute:
            alpha_deg = float(request["alpha_deg"])
            phi_deg = float(request["phi_deg"])
            if not alpha_deg >= 0.0:
                raise CommandError(
                    f"jog: alpha_deg must be >= 0 (the tilt; phi_deg gives its direction), "
                    f"got {alpha_deg:g}"
                )
        else:
            ref = self._fingers[finger].reference
            x, y = _plane_deg(ref.target_p1, ref.target_p2)
            x += float(request["dx_deg"])
            y += float(request["dy_deg"])
            alpha_deg = math.hypot(x, y)
            phi_deg = math.degrees(math.atan2(y, x)) if alpha_deg > 0.0 else 0.0
        try:
            self._controller.check_target_deg(finger, alpha_deg, phi_deg)
        except TargetError as exc:
            raise CommandError(f"jog: {exc}") from None
        if self._sup.fault is not None:
            raise CommandError(f"{self._fault_text()}: reset, then enable")
        if self.state is not DaemonState.ENABLED:
            raise CommandError("gripper is disabled: enable it first")
        self._controller.set_target_deg(finger, alpha_deg, phi_deg)
        ref = self._fingers[finger].reference
        ta, tp = _polar_deg(ref.target_p1, ref.target_p2)
        return {"finger": finger, "target_alpha_deg": ta, "target_phi_deg": tp}

    def _start_recording(self, recording: Recording) -> Reply:
        if self._recording is not None:
            raise CommandError(
                f"busy: recording to {self._recording.path} for "
                f"{self._recording.seconds - self._recording.elapsed_s:.1f} s more"
            )
        self._recording = recording
        return {"path": str(recording.path), "seconds": recording.seconds}

    # -- the control socket's handler (server thread) -----------------------------------------
    def handle(self, request: Request) -> Reply:
        """Check a request, answer ``status`` here, hand the rest to the loop; log it."""
        error = self.table.check(request)
        if error is not None:
            return error
        cmd = request["cmd"]
        if cmd == "status":
            return self.status()
        if self.state is DaemonState.STARTING or self.state is DaemonState.SHUTDOWN:
            return error_reply(f"gripperd is {self.state}: no commands now")
        if cmd == "record":
            try:
                request = {"cmd": "record", "_recording": self._prepare_recording(request)}
            except CommandError as exc:
                return self._logged(request, error_reply(str(exc)))
        reply = self.mailbox.submit(request, self.config.daemon.command_timeout_s)
        if "ok" not in reply:
            reply = {"ok": True, **reply}
        return self._logged(request, reply)

    def _logged(self, request: Request, reply: Reply) -> Reply:
        args = {k: v for k, v in request.items() if k != "cmd" and not k.startswith("_")}
        if reply.get("ok", True):
            if "state" in reply:
                args["state"] = reply["state"]
            self._log.info("command", cmd=request["cmd"], **args)
        else:
            self._log.warning("command_refused", cmd=request["cmd"], **args, error=reply["error"])
        return reply

    def _prepare_recording(self, request: Request) -> Recording:
        seconds = float(request["seconds"])
        limit = self.config.record.max_seconds
        if not (math.isfinite(seconds) and 0.0 < seconds <= limit):
            raise CommandError(f"record: seconds must be > 0 and <= {limit:g}, got {seconds:g}")
        try:
            name = check_name(request.get("name") or default_name())
        except ValueError as exc:
            raise CommandError(f"record: {exc}") from None
        directory = self._record_dir
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CommandError(
                f"record: cannot create {directory}: {exc.strerror or exc} (record.directory)"
            ) from None
        return Recording(directory.resolve() / name, seconds, self._dt)

    def status(self) -> Reply:
        """The status reply, from values the loop has published (server thread)."""
        sup = self._sup
        fault = (
            None
            if sup.fault is None
            else {"code": str(sup.fault), "message": sup.message, "cause_active": sup.cause_active}
        )
        coils = self._tick.written
        fingers = []
        for f, fc in enumerate(self._fingers):
            ref = fc.reference
            p1, p2 = fc.p1, fc.p2
            a, phi = _polar_deg(p1, p2)
            ra, rphi = _polar_deg(ref.p1, ref.p2)
            ta, tphi = _polar_deg(ref.target_p1, ref.target_p2)
            x, y = _plane_deg(p1, p2)
            tx, ty = _plane_deg(ref.target_p1, ref.target_p2)
            err = _tip_angle_deg(p1, p2, ref.target_p1, ref.target_p2)
            fingers.append(
                _known(
                    {
                        "finger": f,
                        "alpha_deg": a,
                        "phi_deg": phi,
                        "ref_alpha_deg": ra,
                        "ref_phi_deg": rphi,
                        "target_alpha_deg": ta,
                        "target_phi_deg": tphi,
                        "x_deg": x,
                        "y_deg": y,
                        "target_x_deg": tx,
                        "target_y_deg": ty,
                        "error_deg": err,
                        "coil": coils[f],
                        "settled": ref.settled and err < self._settled_deg,
                    }
                )
            )
        return {
            "ok": True,
            "state": str(self.state),
            "backend": self.config.hal.backend,
            "uptime_s": round(time.monotonic() - self._t_start, 3),
            "fault": fault,
            "fingers": fingers,
            "loop": self._loop_figures(),
            "recording": self._recording_status(),
        }

    def _loop_figures(self) -> dict[str, float | int | None] | None:
        """The loop figures, recomputed at most every ``_FIGURES_MAX_AGE_S`` (server thread).

        Percentiles over the statistics window cost a few hundred microseconds with the
        GIL held, time the loop thread may be waiting for: a client polling ``status``
        without pause must not cost the loop that on every request.  Counters are fresh.
        """
        loop = self.loop
        if loop is None:
            return None
        now = time.monotonic()
        cached = self._figures
        if cached is None or now - self._figures_at > _FIGURES_MAX_AGE_S:
            cached = self._figures = rounded(loop.figures())
            self._figures_at = now
        return {**cached, "ticks": loop.ticks, "overruns": loop.overruns, "skipped": loop.skipped}

    def _recording_status(self) -> dict[str, Any] | None:
        active = self._recording
        if active is not None:
            return {
                "active": True,
                "path": str(active.path),
                "seconds": active.seconds,
                "elapsed_s": round(active.elapsed_s, 3),
            }
        last = self.writer.last
        if last is None:
            return None
        if not self.writer.last_written.is_set():  # recorded; the writer is at its file
            return {
                "active": True,
                "path": str(last.path),
                "seconds": last.seconds,
                "elapsed_s": round(last.elapsed_s, 3),
            }
        return {
            "active": False,
            "path": str(last.path),
            "seconds": last.seconds,
            "rows": last.rows,
            "error": last.error,
        }


def _known(values: dict[str, Any]) -> dict[str, Any]:
    """JSON has no NaN: a value that is not known (a NaN reading) is null."""
    return {
        k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in values.items()
    }


_COUNTS: Final = frozenset({"ticks", "overruns", "skipped"})


def rounded(figures: dict[str, float]) -> dict[str, float | int | None]:
    """Loop figures for a log line or a reply: counts as integers, times to 0.1 (us);
    null before the first tick."""
    return {
        k: (int(v) if k in _COUNTS else round(v, 1)) if math.isfinite(v) else None
        for k, v in figures.items()
    }
