"""The daemon's loop side: the tick it runs, the commands it applies, what it publishes.

Every change of state goes through ``gripperd.daemon.states``; this module says when its
events happen.  It runs in the loop's process, which has no other thread, and talks to the
control process only through the shared memory and the channel's pipes, never blocking.
docs/daemon.md.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import time
from collections import deque
from typing import TYPE_CHECKING, Any, Final

import structlog

from gripperd.control.gripper import TargetError
from gripperd.daemon import shared as sh
from gripperd.daemon.channel import ChannelEnd, Message
from gripperd.daemon.commands import CommandError, Reply, error_reply, state_reply
from gripperd.daemon.pulse import Pulse
from gripperd.daemon.recorder import RecordBuffer
from gripperd.daemon.sdnotify import Notifier, WatchdogGate, format_status
from gripperd.daemon.states import DRIVING_STATES, STATES, DaemonState, Event, Refusal, transition
from gripperd.display import plane_deg, polar_deg, polar_of_xy
from gripperd.safety.supervisor import CAUSE_NAMES, Fault
from hal.errors import HalError
from hal.types import N_FINGERS

if TYPE_CHECKING:
    from gripperd.control.finger import FingerController
    from gripperd.daemon.config import DaemonSetup
    from gripperd.loop.fixed_rate import FixedRateLoop
    from gripperd.loop.tick import ControlTick
    from gripperd.scenario.driver import ScenarioDriver


#: The fault codes in the order their index is published (``shared.FAULT``).
FAULTS: Final = tuple(Fault)

#: How often the loop looks at the command pipe even without a hint [s].
_POLL_EVERY_S: Final = 0.1
#: Shortest interval between two publications of the status [s] (between them, a change of
#: state, a fault or a command's reply publishes at once).  A publication costs about 5 us,
#: a third of a quiet tick: every 5 ms keeps the snapshot fresher than any client reads it
#: (gripperctl polls at 10 Hz at most) at a tenth of a tick's cost at 2 kHz.
_PUBLISH_EVERY_S: Final = 0.005
#: How often the backend's diagnostics go to the control process [s] (a few Hz: they
#: allocate, and ``status`` shows them; never per tick).
DIAGNOSTICS_EVERY_S: Final = 0.25
#: Commands read from the pipe and not yet applied, at most (the rest wait in the pipe).
_MAX_QUEUED: Final = 16
#: A control process whose heartbeat has not moved for this long is taken as hung [s].
CONTROL_TIMEOUT_S: Final = 10.0


class Daemon:
    """The loop's tick (``__call__``), the commands it applies, what it publishes."""

    def __init__(
        self,
        setup: DaemonSetup,
        tick: ControlTick,
        notifier: Notifier,
        shared: sh.SharedRegion,
        channel: ChannelEnd | None = None,
        *,
        driver: ScenarioDriver | None = None,
        trace: RecordBuffer | None = None,
        start_enabled: bool | None = None,
    ) -> None:
        self.setup = setup
        self.tick = tick
        self._controller = tick.controller
        self._fingers: tuple[FingerController, ...] = tick.controller.fingers
        self._sup = tick.supervisor
        self._backend = tick.backend
        self._notifier = notifier
        self._shared = shared
        self._ints = shared.ints
        self._channel = channel
        self.driver = driver
        self._trace = trace
        self._dt = setup.period_s
        self._rate_hz = setup.rate_hz
        self._start_enabled = setup.daemon.start_enabled if start_enabled is None else start_enabled
        self._reset_timeout_s = setup.daemon.reset_timeout_s
        self._per_tick = setup.daemon.commands_per_tick
        self._log = structlog.get_logger("gripperd.daemon")
        self._record = (
            RecordBuffer(shared.record_ticks, shared.record) if shared.record_ticks else None
        )
        self._recording = False
        self._record_id = 0
        # Pinged only from this loop's own progress: a stalled loop stops the pings.
        # A latched fault does NOT stop them: a restart would lose the latch.
        self._watchdog = WatchdogGate(notifier)
        self.loop: FixedRateLoop | None = None
        self.state = DaemonState.STARTING
        self._state_index = STATES.index(self.state)
        self.executed = 0
        self._queue: deque[Message] = deque()
        self._deferred: deque[Message] = deque()
        self._outbox: deque[Message] = deque()
        self._hint_seen = self._estops_seen = 0
        self._next_poll = 0
        self._poll_every = max(1, round(_POLL_EVERY_S * self._rate_hz))
        self._publish_every = max(1, math.ceil(_PUBLISH_EVERY_S * self._rate_hz))
        self._status_every = round(setup.status_interval_s * self._rate_hz)
        self._next_publish = 0
        self._published_fault: Fault | None = None
        #: The e-stop requests latched but not yet acknowledged: the acknowledgement goes
        #: out with the status that shows the fault, so that a ``status`` right after the
        #: ``estop`` reply never shows the state from before it.
        self._estop_acks_due: int | None = None
        self._diagnostics_every = max(1, round(DIAGNOSTICS_EVERY_S * self._rate_hz))
        self._next_diagnostics = 0
        self._diagnostics_failed = False
        self._overruns_logged = 0
        self._next_overrun_log = 0
        #: Set from a signal handler: the reason of an e-stop or a suspension (Ctrl-Z).
        self.signal_estop: str | None = None
        self.suspend_requested = False
        self._signal_estop_s = -math.inf
        self._beat_seen = -1
        self._beat_at = 0
        self._beat_timeout_ticks = round(CONTROL_TIMEOUT_S * self._rate_hz)
        #: Why the daemon must stop on its own (the control process died), else None.
        self.failure: str | None = None
        self._pulse = Pulse.of(setup)  # None: no calibration store, no pulses

    # -- lifecycle (loop thread) --------------------------------------------------------------
    def started(self) -> None:
        """The backend is open and the first positions are read: leave ``starting``."""
        self._shared.status[sh.STARTED_S] = time.monotonic()
        self._event(Event.STARTED_ENABLED if self._start_enabled else Event.STARTED)
        self._publish(time.monotonic())

    def stopped(self) -> None:
        """The loop has stopped (the backend is closed: coils off): tell the control process."""
        if self._recording:  # keep what was recorded: no lost data
            self._recording_done(cut_short=True)
        self._event(Event.STOP)
        self._publish(time.monotonic())
        self._send_replies()
        if self._channel is not None:
            self._channel.send({"event": "shutdown"})

    # -- the state machine (loop thread) -------------------------------------------------------
    def _event(self, event: Event, **why: Any) -> None:
        """The loop's own news (started, a fault latched, stopped): never refused."""
        outcome = transition(self.state, event)
        if isinstance(outcome, Refusal):
            raise RuntimeError(f"{event} in state {self.state}: {outcome.reason}")
        self._set_state(outcome, **why)

    def _command_state(self) -> DaemonState:
        """The state a command meets: ``fault`` as soon as the supervisor has latched one,
        also in the tick that latched it, before its end makes it the state (the fault is
        logged only after that tick has written its coils)."""
        return DaemonState.FAULT if self._sup.fault is not None else self.state

    def _command(self, event: Event, **why: Any) -> DaemonState:
        """A command's event from the state it meets: the state after it (moved to), or
        ``CommandError`` with the table's refusal."""
        current = self._command_state()
        outcome = self._allowed(event)
        if outcome is not current:
            self._set_state(outcome, **why)
        return outcome

    def _allowed(self, event: Event) -> DaemonState:
        """Where a command's event leads, without moving; ``CommandError`` if refused."""
        outcome = transition(self._command_state(), event)
        if isinstance(outcome, Refusal):
            raise CommandError(outcome.text(fault=self._fault_description()))
        return outcome

    def _set_state(self, state: DaemonState, **why: Any) -> None:
        if state is self.state:
            return
        previous = self.state
        self.state = state
        self._state_index = STATES.index(state)
        self.tick.enabled = state in DRIVING_STATES
        self._next_publish = 0  # publish at once
        self._log.info("state", state=str(state), previous=str(previous), **why)
        if previous is not DaemonState.STARTING:  # READY=1 carries the first state
            self._notifier.status(format_status(str(state), rate_hz=self._rate_hz))

    # -- the tick (loop thread) ---------------------------------------------------------------
    def __call__(self, k: int, deadline_s: float) -> bool:
        ints = self._ints
        if ints[sh.ESTOP_REQUESTS] != self._estops_seen or self.signal_estop is not None:
            self._outside_estop()
        sup = self._sup
        loop = self.loop
        lateness = loop.lateness_s if loop is not None else 0.0
        sup.check_schedule(k, lateness)  # before any command: a stall refuses an enable
        channel = self._channel
        if channel is not None and (
            ints[sh.REQUEST_HINT] != self._hint_seen or k >= self._next_poll
        ):
            self._poll(k)
        if self._queue or self._deferred:
            self._drain()
        # Controller time: executed ticks times the period.  The reference, the estimators
        # and a tick-driven plant (sim, the CAN node) all advance one period per executed
        # tick, so after skipped deadlines a scenario stays in step with them.
        t = self.executed * self._dt
        self.executed += 1
        tick = self.tick
        if self.driver is not None and tick.enabled:
            self.driver.apply(t, tick.command)
        keep = tick(k, deadline_s)
        if sup.fault is not None and self.state is not DaemonState.FAULT:
            self._fault_latched()
        pulse = self._pulse
        if pulse is not None and pulse.left:
            state = self.state
            pulse.after_tick(
                tick, sup.fault is None and state is DaemonState.DISABLED, state in DRIVING_STATES
            )
        enabled = tick.enabled
        record = self._record
        if self._recording and record is not None:
            full = record.add(
                deadline_s, lateness, enabled, self._fingers, tick.written, tick.measurement.lvdt_m
            )
            ints[sh.RECORD_TICKS] = record.ticks
            if full:
                self._recording_done(cut_short=False)
        trace = self._trace
        if trace is not None and not trace.full:
            trace.add(
                deadline_s, lateness, enabled, self._fingers, tick.written, tick.measurement.lvdt_m
            )
        self._watchdog.tick(keep)
        self._periodic(k, deadline_s, loop)
        if self.suspend_requested:
            self._suspend()
        return keep and self.failure is None

    def _periodic(self, k: int, deadline_s: float, loop: FixedRateLoop | None) -> None:
        """Publication (and the replies waiting for it), overrun events, STATUS=."""
        if (k >= self._next_publish or self._outbox) and self._publish(deadline_s):
            self._next_publish = k + self._publish_every
            if self._outbox:
                self._send_replies()
        if k >= self._next_diagnostics:
            self._next_diagnostics = k + self._diagnostics_every
            self._send_diagnostics()
        if loop is None:
            return
        if loop.skipped != self._overruns_logged and self.executed >= self._next_overrun_log:
            self._overrun_event(loop)
        every = self._status_every
        if every and self.executed % every == 0:
            self._notifier.status(  # systemctl status; the percentiles are not the loop's job
                format_status(
                    str(self.state),
                    rate_hz=self._rate_hz,
                    ticks=loop.ticks,
                    missed=loop.skipped,
                    lateness_max_us=round(loop.lateness.max * 1e6, 1),
                )
            )

    def _overrun_event(self, loop: FixedRateLoop) -> None:
        """At most one event a second, however many overruns: an event, never per tick."""
        self._log.warning(
            "overruns",
            missed=loop.skipped - self._overruns_logged,
            missed_total=loop.skipped,
            overruns_total=loop.overruns,
            lateness_max_us=round(loop.lateness.max * 1e6, 1),
        )
        self._overruns_logged = loop.skipped
        self._next_overrun_log = self.executed + round(self._rate_hz)

    def _fault_latched(self) -> None:
        sup = self._sup
        self.tick.command.all_off()  # belt and braces: the supervisor forced them off
        self._log.error("fault", code=str(sup.fault), error=sup.message, coils="off")
        self._event(Event.ESTOP if sup.fault is Fault.ESTOP else Event.FAULT, code=str(sup.fault))
        with contextlib.suppress(HalError):
            self._backend.report_fault(str(sup.fault), estop=sup.fault is Fault.ESTOP)

    def _outside_estop(self) -> None:
        """An e-stop from the control socket (shared counter) or from a signal.

        Latched and the coils dropped at once; logged after this tick's write.  Commands
        sent before it (a reset, an enable, a jog still in the pipe) are refused after it.
        """
        requests = self._ints[sh.ESTOP_REQUESTS]
        if requests != self._estops_seen:
            self._estops_seen = requests
            self._estop("e-stop from the control socket")
            self._estop_acks_due = requests
            self._next_publish = 0  # publish (and acknowledge) this tick
        reason = self.signal_estop
        if reason is not None:
            self.signal_estop = None
            self._signal_estop_s = time.monotonic()
            self._estop(f"e-stop by signal {reason}")

    def _suspend(self) -> None:
        """Ctrl-Z (SIGTSTP): an e-stop latched and the coils written off, then stop."""
        if self._sup.fault is None:
            self._estop("suspended by SIGTSTP (Ctrl-Z): coils off before stopping")
        if self.tick.written != [0, 0, 0]:
            return  # this tick wrote its coils before the latch: the next one writes off
        self.suspend_requested = False
        self._log.warning("suspending", signal="SIGTSTP", coils="off")
        os.kill(os.getpid(), signal.SIGSTOP)

    def _estop(self, message: str) -> None:
        """Latch an e-stop; the tick's fault check logs it once the coils are written."""
        self._sup.estop(message)
        self.tick.command.all_off()
        with contextlib.suppress(HalError):  # can: the node latches it too, first thing
            self._backend.estop()

    # -- publishing (loop thread, every few ticks and on a change) ------------------------------
    def _send_replies(self) -> None:
        channel = self._channel
        outbox = self._outbox
        while outbox:
            message = outbox.popleft()
            if channel is not None:
                channel.send(message)

    def _send_diagnostics(self) -> None:
        """The backend's diagnostics to the control process, for ``status`` (a few Hz)."""
        channel = self._channel
        if channel is None:
            return
        try:
            values = dict(self._backend.diagnostics())
        except Exception as exc:  # a backend's bug must not stop the loop: said once
            if not self._diagnostics_failed:
                self._diagnostics_failed = True
                self._log.warning("diagnostics_failed", error=repr(exc))
            return
        channel.send({"event": "diagnostics", "values": values})

    def _publish(self, now_s: float) -> bool:
        """Publish the status; False if the control process held the lock (next time)."""
        shared = self._shared
        if not shared.lock.acquire(False):
            return False
        try:
            st = shared.status
            sup = self._sup
            st[sh.PUBLISHED_S] = now_s
            st[sh.STATE] = self._state_index
            fault = sup.fault
            if fault is not self._published_fault:
                st[sh.FAULT] = -1.0 if fault is None else FAULTS.index(fault)
            st[sh.RESET_BLOCKED] = 1.0 if sup.reset_blocked else 0.0
            st[sh.CAUSES] = sup.cause_bits
            loop = self.loop
            if loop is not None:
                st[sh.TICKS] = loop.ticks
                st[sh.OVERRUNS] = loop.overruns
                st[sh.SKIPPED] = loop.skipped
            written = self.tick.written
            i = sh.FINGERS
            for f in range(N_FINGERS):
                fc = self._fingers[f]
                ref = fc.reference
                st[i] = fc.p1
                st[i + 1] = fc.p2
                st[i + 2] = ref.p1
                st[i + 3] = ref.p2
                st[i + 4] = ref.target_p1
                st[i + 5] = ref.target_p2
                st[i + 6] = written[f]
                st[i + 7] = 1.0 if ref.settled else 0.0
                i += sh.FINGER_VALUES
            if fault is not self._published_fault:
                shared.set_text(sup.message)
                self._published_fault = fault
            acks = self._estop_acks_due
            if acks is not None and self.state is DaemonState.FAULT:
                self._ints[sh.ESTOP_ACKS] = acks
                self._estop_acks_due = None
        finally:
            shared.lock.release()
        return True

    # -- commands (loop thread, from the channel) ---------------------------------------------
    def _poll(self, k: int) -> None:
        channel = self._channel
        assert channel is not None
        ints = self._ints
        self._hint_seen = ints[sh.REQUEST_HINT]
        if k >= self._next_poll:  # every 0.1 s: is the control process still alive?
            self._next_poll = k + self._poll_every
            beat = ints[sh.CONTROL_BEAT]
            if beat != self._beat_seen:
                self._beat_seen = beat
                self._beat_at = self.executed
            elif self.executed - self._beat_at > self._beat_timeout_ticks:
                self._control_lost(f"the control process has not run for {CONTROL_TIMEOUT_S:g} s")
                return
        channel.flush()
        if len(self._queue) >= _MAX_QUEUED:
            return  # apply what is taken before reading more
        if not channel.poll():
            self._control_lost("the control process exited")
            return
        inbox = channel.inbox
        while inbox:
            self._queue.append(inbox.popleft())

    def _control_lost(self, why: str) -> None:
        """The control process is gone or hung: nobody can command or e-stop through the
        socket.  Latch, drop the coils, stop (systemd restarts gripperd, disabled)."""
        if self.failure is not None:
            return
        self.failure = f"{why}: operators can no longer reach gripperd"
        self._channel = None
        self._sup.trip(self.failure)
        self.tick.command.all_off()
        self._log.error("control_process_lost", error=self.failure, coils="off")

    def _drain(self) -> None:
        """Apply at most ``daemon.commands_per_tick`` requests: deferred ones first."""
        budget = self._per_tick
        deferred = self._deferred
        for _ in range(len(deferred)):
            if budget == 0:
                return
            budget -= 1
            self._answer(deferred.popleft())
        queue = self._queue
        while queue and budget:
            request = queue[0]
            taken = self._take(request)
            if taken is None:
                return  # the control process holds the lock: next tick
            queue.popleft()
            budget -= 1
            if taken:
                self._answer(request)

    def _take(self, request: Message) -> bool | None:
        """Take ``request`` to apply it, unless it was cancelled (its client was told it
        timed out) or its deadline passed (then cancel it): under the shared lock, so the
        control process's "not applied" is the truth.  None: the lock is busy."""
        shared = self._shared
        if not shared.lock.acquire(False):
            return None
        try:
            ints = shared.ints
            rid = int(request.get("id", 0))
            if rid <= ints[sh.CANCELLED_ID]:
                return False
            if time.monotonic() > request.get("deadline", math.inf):
                ints[sh.CANCELLED_ID] = rid
                return False
            ints[sh.TAKEN_ID] = rid
            return True
        finally:
            shared.lock.release()

    def _answer(self, request: Message) -> None:
        try:
            reply = self.apply(request)
        except Exception as exc:  # a command's bug must not stop the loop
            reply = error_reply(f"internal error: {type(exc).__name__}: {exc}")
        if reply is None:
            self._deferred.append(request)
            return
        self._reply(request, reply)

    def _reply(self, request: Message, reply: Reply) -> None:
        """Sent after the next publication, so a status asked for after it shows it."""
        self._outbox.append({"id": request.get("id"), "reply": reply})

    def apply(self, request: Message) -> Reply | None:
        """Apply one checked request; None: not yet (a reset waiting for its cause to go)."""
        cmd = request.get("cmd")
        if cmd in ("reset", "enable", "jog", "pulse") and self._before_an_estop(request):
            return error_reply(
                f"{cmd}: an e-stop came after this request was sent: not applied "
                "(send it again if it still holds)"
            )
        try:
            if cmd == "enable":
                return self._enable()
            if cmd == "disable":
                return self._disable()
            if cmd == "reset":
                return self._reset(request)
            if cmd == "jog":
                return self._jog(request)
            if cmd == "record":
                return self._start_recording(int(request["ticks"]), int(request.get("id", 0)))
            if cmd == "pulse":
                return self._start_pulse(request)
        except CommandError as exc:
            return error_reply(str(exc))
        return error_reply(f"internal error: {cmd!r} is not a loop command")

    def _before_an_estop(self, request: Message) -> bool:
        """Whether ``request`` was sent before the last e-stop (socket or signal)."""
        estops = request.get("estops")
        if isinstance(estops, int) and estops < self._estops_seen:
            return True
        sent = request.get("sent")
        return isinstance(sent, float) and sent < self._signal_estop_s

    def _fault_description(self) -> str:
        sup = self._sup
        return f"{sup.fault}: {sup.message}"

    def _enable(self) -> Reply:
        before = self.state
        state = self._command(Event.ENABLE, by="command")
        if state is not before:  # hold the pose the fingers are in: nothing moves until a jog
            self._controller.reset(self.tick.measurement)
        return state_reply(state)

    def _disable(self) -> Reply:
        return state_reply(self._command(Event.DISABLE, by="command"))

    def _reset(self, request: Message) -> Reply | None:
        current = self._command_state()
        state = self._allowed(Event.RESET)
        if state is current:  # no fault latched: nothing done
            return state_reply(state)
        sup = self._sup
        deadline = request.get("_reset_deadline")
        if deadline is None:  # the first attempt: the operator's reset edge
            sup.release_estop()
            with contextlib.suppress(HalError):
                self._backend.clear_estop()
            # Wall time, not ticks: with the link down every tick waits for a read timeout.
            deadline = request["_reset_deadline"] = time.monotonic() + self._reset_timeout_s
        fault, message = str(sup.fault), sup.message
        if sup.reset():
            with contextlib.suppress(HalError):
                self._backend.report_fault(None)
            self._log.info("fault_reset", code=fault, error=message)
            self._set_state(state, by="reset")
            return state_reply(state)
        if time.monotonic() < deadline:
            return None  # try again next tick: e.g. the node's answer to ESTOP CLEAR
        held = ", ".join(sup.causes())
        return error_reply(
            f"cannot reset: the cause is still present ({held}); latched fault {fault}: {message}",
            state=current,
        )

    def _jog(self, request: Message) -> Reply:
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
            x, y = plane_deg(ref.target_p1, ref.target_p2)
            alpha_deg, phi_deg = polar_of_xy(
                x + float(request["dx_deg"]), y + float(request["dy_deg"])
            )
        if not (math.isfinite(alpha_deg) and math.isfinite(phi_deg)):
            raise CommandError("jog: the target must be finite")
        try:
            self._controller.check_target_deg(finger, alpha_deg, phi_deg)
        except TargetError as exc:
            raise CommandError(f"jog: {exc}") from None
        self._allowed(Event.JOG)
        self._controller.set_target_deg(finger, alpha_deg, phi_deg)
        ref = self._fingers[finger].reference
        ta, tp = polar_deg(ref.target_p1, ref.target_p2)
        tx, ty = plane_deg(ref.target_p1, ref.target_p2)
        return {
            "ok": True,
            "finger": finger,
            "target_alpha_deg": ta,
            "target_phi_deg": tp if math.isfinite(tp) else None,
            "target_x_deg": tx,
            "target_y_deg": ty,
        }

    def _start_pulse(self, request: Message) -> Reply:
        pulse = self._pulse
        if pulse is None:
            raise CommandError("pulse: this gripperd takes no pulses (no calibration store)")
        state = self._command_state()
        if state is not DaemonState.DISABLED:
            raise CommandError(
                f"pulse: only while disabled (coils off, no fault latched); the state is "
                f"{state}{': ' + self._fault_description() if state is DaemonState.FAULT else ''}"
            )
        finger, coil = int(request["finger"]), int(request["coil"])
        ticks = pulse.start(
            self.tick, finger, coil, float(request["level"]), float(request["seconds"])
        )
        self._next_publish = 0  # show the coil at once
        return {"ok": True, "finger": finger, "coil": coil, "ticks": ticks}

    # -- recordings -----------------------------------------------------------------------------
    def _start_recording(self, ticks: int, rid: int) -> Reply:
        self._allowed(Event.RECORD)
        record = self._record
        if record is None:
            raise CommandError("record: recordings are off (record.max_seconds is 0)")
        if self._recording:
            raise CommandError("busy: a recording is under way")
        record.start(ticks)
        ints = self._ints
        ints[sh.RECORD_TICKS] = 0
        ints[sh.RECORD_ID] = rid
        ints[sh.RECORD_ACTIVE] = 1
        self._recording = True
        self._record_id = rid
        return {"ok": True, "ticks": ticks}

    def _recording_done(self, *, cut_short: bool) -> None:
        record = self._record
        assert record is not None
        self._recording = False
        self._ints[sh.RECORD_ACTIVE] = 0
        self._outbox.append(
            {
                "event": "recorded",
                "id": self._record_id,
                "ticks": record.ticks,
                "cut_short": cut_short,
            }
        )


def cause_names(bits: float) -> list[str]:
    """The cause names of a published ``CAUSES`` mask."""
    mask = int(bits)
    return [name for i, name in enumerate(CAUSE_NAMES) if mask & (1 << i)]
