"""The software gripper node: on the bus, what the gripper's electronics do.

``GripperNode`` runs the ``sim`` backend's plant behind the wire protocol of ``hal.can``,
with the node's own safety (``hal.node.safety``); ``serve`` is its receive loop.  Its
rules, which the real electronics need as well: docs/can-protocol.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Final

import can
import structlog

from hal.can import codec
from hal.can.codec import EvidenceWindow, FrameError, SeqStatus, SequenceTracker
from hal.can.config import CanConfig
from hal.can.protocol import (
    ESTOP_GRIPPERD,
    ESTOP_NODE,
    HEARTBEAT_GRIPPERD,
    HEARTBEAT_NODE,
    LAYOUTS,
    EStopAction,
    FaultCode,
    LayoutSpec,
    NodeState,
)
from hal.errors import HalError, HalFaultError
from hal.model.kinematics import polar_from_tilt
from hal.model.lvdt import tilt_from_bellows
from hal.node.safety import NodeSafety
from hal.sim.backend import SimBackend
from hal.types import N_FINGERS, CoilCommand, Measurement

#: Sends one frame (``bus.send``); may raise ``can.CanError``.
Send = Callable[[can.Message], None]

#: Longest single wait of ``serve`` for a frame [s]: how soon a stop request is seen.
MAX_WAIT_S: Final = 0.01

_SEQ_MASK: Final = 0xFF
_INVALID_READINGS: Final = [math.nan] * (3 * N_FINGERS)
_HOST_FAULTED: Final = frozenset({NodeState.FAULT, NodeState.ESTOP})


def node_receive_ids(layout: LayoutSpec) -> tuple[int, ...]:
    """The identifiers the node listens to in ``layout`` (for the bus's receive filters):
    gripperd's frames, and its own (which nobody else may send)."""
    return (
        ESTOP_GRIPPERD.frame_id,
        layout.sync.frame_id,
        layout.command.frame_id,
        HEARTBEAT_GRIPPERD.frame_id,
        *node_own_ids(layout),
    )


def node_own_ids(layout: LayoutSpec) -> tuple[int, ...]:
    """The identifiers the node sends in ``layout``: received, they come from someone else."""
    return (ESTOP_NODE.frame_id, *layout.lvdt_ids, HEARTBEAT_NODE.frame_id)


@dataclass(slots=True)
class NodeCounters:
    """What the node received, sent and ignored since it started."""

    received: int = 0
    sent: int = 0
    syncs: int = 0
    syncs_stale: int = 0  # stale or repeated SYNC seq: evidence
    syncs_unanswered: int = 0  # of those, for one of the last two ticks answered
    commands_applied: int = 0  # first valid in-sequence COMMAND of a SYNC
    commands_repeated: int = 0  # the same COMMAND again for the same SYNC: ignored
    commands_conflicting: int = 0  # a different COMMAND for the same SYNC: coils off, evidence
    commands_stale: int = 0  # seq is not the last SYNC's: ignored, evidence
    commands_refused: int = 0  # in ESTOP, FAULT, the host lost or faulted: ignored
    host_heartbeats: int = 0
    host_heartbeats_stale: int = 0  # frozen or old counter: ignored, feeds no watchdog
    estops: int = 0
    clears: int = 0  # CLEARs accepted (the reset edge)
    clears_refused: int = 0  # CLEARs not from gripperd's reset: ignored, evidence
    foreign_frames: int = 0  # frames on the node's own identifiers: evidence
    bad_frames: int = 0  # known id, payload that does not decode (length, values, RTR)
    unknown_frames: int = 0  # an id the node does not listen to, or an extended id
    error_frames: int = 0
    unstarted: int = 0  # frames before ``start``: dropped
    send_errors: int = 0
    bus_errors: int = 0
    command_timeouts: int = 0
    host_timeouts: int = 0
    host_faults: int = 0  # times the host's heartbeat turned to FAULT or ESTOP
    plant_faults: int = 0
    limit_faults: int = 0  # ENVELOPE, COIL_DUTY and SEQUENCE latches

    @property
    def ignored(self) -> int:
        """Frames received and ignored, whatever the reason."""
        return (
            self.commands_stale
            + self.commands_refused
            + self.commands_repeated
            + self.commands_conflicting
            + self.host_heartbeats_stale
            + self.clears_refused
            + self.foreign_frames
            + self.bad_frames
            + self.unknown_frames
            + self.error_frames
            + self.unstarted
        )


class GripperNode:
    """The gripper's electronics in software: a simulated plant behind the CAN protocol.

    Driven by events on an injected clock, so that tests can feed it frames and a fake
    time: ``handle`` takes one received frame (a frame that cannot be decoded, an unknown
    id or a stale command is counted and ignored: it never raises for a frame), ``poll``
    runs the watchdogs, the heartbeat and the periodic summary, and ``next_deadline``
    says when ``poll`` has work next.
    """

    def __init__(
        self,
        sim: SimBackend,
        can_config: CanConfig,
        send: Send,
        *,
        summary_interval_s: float = 0.0,
    ) -> None:
        self.sim = sim
        self.layout = LAYOUTS[can_config.layout]
        self.heartbeat_period_s = can_config.heartbeat_period_s
        self.safety = NodeSafety(can_config.command_timeout_s, can_config.node_timeout_s)
        self.counters = NodeCounters()
        #: The host's state from its last fresh heartbeat (None: none yet).
        self.host_state: NodeState | None = None
        self.max_alpha_deg = can_config.node_max_alpha_deg
        self.max_coil_on_s = can_config.node_max_coil_on_s
        self._max_alpha_rad = math.radians(can_config.node_max_alpha_deg)
        # The LVDTs read area_ratio x the finger bellows: the closed form on that lever arm.
        finger = sim.finger
        self._lvdt_lever_m = finger.lever_arm_m * finger.area_ratio
        # Coils off, a finger at tilt a moving at w coasts to at most sqrt(a^2 + I w^2 / k)
        # (the bellows' energy; the oil's damping only helps): I / k [s^2], 0 without k.
        k = finger.bending_stiffness_nm_per_rad
        self._coast_s2 = finger.inertia_kgm2 / k if k > 0.0 else 0.0
        self._sample_dt_s = sim.period_s
        self._last_tilt = [math.nan] * (2 * N_FINGERS)  # the previous sample's p1, p2
        self._evidence = EvidenceWindow(
            can_config.sequence_max_errors, can_config.sequence_window_ticks
        )
        self._send_frame = send
        self._counts_per_m = finger.lvdt_counts_per_m
        self._measurement = Measurement()
        self._command = CoilCommand()
        self._off = CoilCommand()
        self._sync_seqs = SequenceTracker()
        #: The seqs of the last two SYNCs answered, oldest first (-1: none).
        self._answered = [-1, -1]
        self._host_counters = SequenceTracker()
        self._estop_counters = SequenceTracker()
        self._sync_seq: int | None = None
        self._tick_command: bytes | None = None  # the COMMAND applied for this SYNC
        self._outside = False  # a finger beyond the envelope at the last sample
        self._plant_failed = False
        self._on_coil = [0] * N_FINGERS  # the coil held on per finger (0: none)
        self._on_since = [0.0] * N_FINGERS
        self._clear_refusal_logged = False
        self._receive_failing = False  # an outage being logged (once each)
        self._send_failing = False
        self._heartbeat_counter = 0
        self._beats = 0  # heartbeats sent since start (the challenges, unwrapped)
        self._burned = 0  # challenges of heartbeats before this one no longer count
        self._estop_counter = 0
        self._summary_interval_s = summary_interval_s
        self._next_heartbeat = math.inf
        self._next_summary = math.inf
        self._running = False
        self._logged = (self.safety.state, self.safety.fault)
        self._log = structlog.get_logger("gripperd.node")
        self._handlers: dict[int, Callable[[bytes, float], None]] = {
            ESTOP_GRIPPERD.frame_id: self._on_estop,
            self.layout.sync.frame_id: self._on_sync,
            self.layout.command.frame_id: self._on_command,
            HEARTBEAT_GRIPPERD.frame_id: self._on_host_heartbeat,
        }
        for frame_id in node_own_ids(self.layout):
            self._handlers[frame_id] = self._on_foreign

    # -- queries ---------------------------------------------------------------------------------
    @property
    def state(self) -> NodeState:
        return self.safety.state

    @property
    def fault(self) -> FaultCode:
        return self.safety.fault

    @property
    def challenge(self) -> int:
        """The counter of the last heartbeat sent: what gripperd's CLEAR must echo."""
        return (self._heartbeat_counter - 1) & _SEQ_MASK

    @property
    def sequence_errors(self) -> int:
        """Frames found out of sequence or foreign (the heartbeat's SeqErrors).

        Stale or repeated SYNCs and host heartbeats, stale or conflicting COMMANDs, frames
        on the node's own ids, refused CLEARs; not LOST SYNCs (gripperd's skipped ticks).
        """
        c = self.counters
        return (
            c.syncs_stale
            + c.commands_stale
            + c.commands_conflicting
            + c.host_heartbeats_stale
            + c.foreign_frames
            + c.clears_refused
        )

    def next_deadline(self) -> float:
        """The time [s] at which ``poll`` has work next (heartbeat, watchdog, summary)."""
        due = min(self._next_heartbeat, self._next_summary, self.safety.next_deadline())
        for f in range(N_FINGERS):
            if self._on_coil[f]:
                due = min(due, self._on_since[f] + self.max_coil_on_s)
        return due

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self, now: float) -> None:
        """The bus is up: a fresh plant (coils off), IDLE, the first heartbeat sent."""
        self.sim.open()
        self.safety.start(now)
        self._plant_failed = False
        self._forget_tilt()
        self._release_coils()
        self._running = True
        self._next_heartbeat = now
        self._next_summary = (
            now + self._summary_interval_s if self._summary_interval_s else math.inf
        )
        self._note_state("started")
        self._heartbeat(now)

    def stop(self, now: float) -> None:
        """Coils off, a last heartbeat, the plant closed.  Safe to call more than once."""
        if not self._running:
            return
        self._coils_off()
        self.safety.stop()
        self._note_state("stopped")
        self._next_heartbeat = now
        self._heartbeat(now)
        self._running = False
        self.sim.close()
        self._log.info("node_stopped", coils="off", **self._figures())

    # -- events ----------------------------------------------------------------------------------
    def handle(self, msg: can.Message, now: float) -> None:
        """One received frame at time ``now`` [s]."""
        c = self.counters
        c.received += 1
        if self._receive_failing:
            self._receive_failing = False
            self._log.info("bus_resumed", failed=c.bus_errors)
        if not self._running:
            c.unstarted += 1
            return
        if msg.is_error_frame:
            c.error_frames += 1
            return
        handler = None if msg.is_extended_id else self._handlers.get(msg.arbitration_id)
        if handler is None:
            c.unknown_frames += 1
            return
        if msg.is_remote_frame:
            c.bad_frames += 1
            return
        handler(bytes(msg.data), now)
        self._note_state("frame")

    def poll(self, now: float) -> None:
        """Watchdogs, the coil duty limit, heartbeat and summary due at ``now`` [s]."""
        if not self._running:
            return
        tripped = self.safety.check(now)
        if tripped is not None:
            self._timed_out(tripped)
        self._check_duty(now)
        if now >= self._next_heartbeat:
            self._heartbeat(now)
        if now >= self._next_summary:
            self._next_summary += self._summary_interval_s
            if self._next_summary <= now:
                self._next_summary = now + self._summary_interval_s
            self._log.info("node_status", **self._figures())
        self._note_state("watchdog")

    def local_estop(self) -> None:
        """The node's own e-stop button: coils off, ESTOP (ESTOP_LOCAL) latched and sent.

        Only gripperd's ESTOP CLEAR releases it, as for a remote stop.
        """
        self._coils_off()
        if self.safety.estop(FaultCode.ESTOP_LOCAL):
            self.counters.estops += 1
            self._clear_refusal_logged = False
            self._log.warning("estop", cause="local button", coils="off")
            self._send_estop_node()
        self._note_state("estop button")

    def internal_fault(self, exc: BaseException) -> None:
        """A bug in the node's own code: coils off, FAULT (INTERNAL) latched."""
        self._coils_off()
        if self.safety.plant_fault(FaultCode.INTERNAL):
            self._clear_refusal_logged = False
            self._log.error("internal_fault", error=repr(exc))
            self._send_estop_node()
        self._note_state("internal")

    def bus_error(self, exc: BaseException) -> None:
        """Receiving failed (bus down, ...); the watchdogs still run.  Logged once per
        outage: the next frame received ends it."""
        self.counters.bus_errors += 1
        if not self._receive_failing:
            self._receive_failing = True
            self._log.error("bus_error", error=str(exc))

    # -- frames ----------------------------------------------------------------------------------
    def _on_sync(self, data: bytes, now: float) -> None:  # noqa: ARG002 - handler signature
        try:
            seq = codec.decode_sync(data)
        except FrameError:
            self.counters.bad_frames += 1
            return
        self.counters.syncs += 1
        tracker = self._sync_seqs
        verdict = tracker.classify(seq)
        if verdict is SeqStatus.STALE or verdict is SeqStatus.REPEATED:
            self.counters.syncs_stale += 1
            self._suspect("SYNC out of sequence")
            if seq in self._answered:
                # One of the last two ticks answered: gripperd compares a late copy of
                # those with the frame it took, and a second, different answer is what it
                # takes for a second node (docs/can-protocol.md, Sequence counters).
                self.counters.syncs_unanswered += 1
                return
        answered = self._answered
        answered[0], answered[1] = answered[1], seq
        self._sync_seq = seq
        self._tick_command = None
        readings = self._sample()
        self._check_envelope(readings)
        state = self.safety.state
        cpm = self._counts_per_m
        if self.layout.fd:
            payload = codec.encode_lvdt_all(seq, state, readings, cpm)
            self._send(self.layout.lvdt[0].frame_id, payload, fd=True)
            return
        for finger, spec in enumerate(self.layout.lvdt):
            payload = codec.encode_lvdt_finger(seq, state, finger, readings, cpm)
            self._send(spec.frame_id, payload)

    def _sample(self) -> list[float]:
        """Advance the plant one period and sample it; invalid readings once it failed."""
        if self._plant_failed:
            return _INVALID_READINGS
        try:
            self.sim.read(self._measurement)
        except HalFaultError as exc:
            self._plant_fault(exc.code, exc.message)
            return _INVALID_READINGS
        except HalError as exc:
            self._plant_fault("hal_error", str(exc))
            return _INVALID_READINGS
        return self._measurement.lvdt_m

    def _check_envelope(self, lv: list[float]) -> None:
        """The node's own envelope on the tilt it measures (closed form of its readings).

        Coils off is all the node can do, and it cannot brake a finger: a finger is out
        once the tilt it would coast to, from its tilt and rate (the last two samples, a
        control period apart), passes ``max_alpha_deg``.
        """
        lever, last = self._lvdt_lever_m, self._last_tilt
        coast = self._coast_s2 / (self._sample_dt_s * self._sample_dt_s)
        limit2 = self._max_alpha_rad * self._max_alpha_rad
        outside = False
        for f in range(N_FINGERS):
            b = 3 * f
            p1, p2 = tilt_from_bellows(lever, lv[b], lv[b + 1], lv[b + 2])
            d1, d2 = p1 - last[2 * f], p2 - last[2 * f + 1]
            last[2 * f], last[2 * f + 1] = p1, p2
            r = math.hypot(p1, p2)
            a = math.asin(1.0 if r > 1.0 else r)  # a NaN reading stays NaN: not outside
            w2 = d1 * d1 + d2 * d2
            if not w2 >= 0.0:  # no previous sample (NaN): the tilt alone
                w2 = 0.0
            stop2 = a * a + coast * w2
            if stop2 > limit2:
                outside = True
                if self.safety.state != NodeState.FAULT:
                    self._latch(
                        FaultCode.ENVELOPE,
                        finger=f,
                        alpha_deg=round(math.degrees(polar_from_tilt(p1, p2)[0]), 1),
                        coasting_to_deg=round(math.degrees(math.sqrt(stop2)), 1),
                        limit_deg=self.max_alpha_deg,
                    )
        self._outside = outside

    def _on_command(self, data: bytes, now: float) -> None:
        c = self.counters
        cmd = self._command
        try:
            seq = codec.decode_command(data, cmd)
        except FrameError:
            c.bad_frames += 1
            return
        coil = cmd.coil
        all_off = not (coil[0] or coil[1] or coil[2])
        if seq != self._sync_seq:
            c.commands_stale += 1
            if all_off:  # coils off is always safe, whatever the sequence
                self._coils_off()
            self._suspect("COMMAND for another SYNC")
            return
        first = self._tick_command
        if first is not None:  # a second COMMAND for this SYNC
            if data == first:
                c.commands_repeated += 1  # the same again: harmless
                return
            # Two senders: which one is gripperd is unknown, so neither drives the coils.
            c.commands_conflicting += 1
            self._coils_off()
            self._suspect("two different COMMANDs for one SYNC")
            return
        self._tick_command = data
        if not self.safety.accepts_commands:
            c.commands_refused += 1
            return
        self._drive(cmd, now)
        self.safety.command_applied(now)
        c.commands_applied += 1

    def _on_estop(self, data: bytes, now: float) -> None:  # noqa: ARG002 - handler signature
        try:
            estop = codec.decode_estop(data)
        except FrameError:  # like every malformed frame: counted, ignored; only STOP stops
            self.counters.bad_frames += 1
            return
        verdict = self._estop_counters.classify(estop.counter)
        if estop.action == EStopAction.STOP:
            self.counters.estops += 1
            self._coils_off()
            if self.safety.estop(FaultCode.ESTOP_REMOTE):
                self._clear_refusal_logged = False
                self._log.warning("estop", remote_fault=codec.fault_name(estop.fault))
            return
        refusal = self._clear_refusal(estop, verdict)
        if refusal is not None:
            self.counters.clears_refused += 1
            self._burned = self._beats  # one guess per challenge: the next heartbeat's
            if self.safety.latched and not self._clear_refusal_logged:
                self._clear_refusal_logged = True  # once per latch: a flood logs nothing more
                self._log.warning("clear_refused", reason=refusal, state=self.safety.state.name)
            self._suspect("CLEAR not from gripperd's reset")
            return
        if not self.safety.latched:
            return
        cause = self._cause_present()
        if cause is not None:
            self._log.warning("clear_refused", reason=cause, state=self.safety.state.name)
            return
        self.counters.clears += 1
        left = self.safety.clear()
        self._evidence.reset()
        self._clear_refusal_logged = False
        if left == NodeState.FAULT and self._plant_failed:  # a fresh experiment
            self._plant_failed = False
            self.sim.reset()
            self._forget_tilt()
            self._log.warning("plant_reset", ticks=0)
        self._log.info("estop_cleared", left=str(left.name if left else None))

    def _clear_refusal(self, clear: codec.EStop, verdict: SeqStatus) -> str | None:
        """Why a CLEAR is not gripperd's reset edge, or None (docs/can-protocol.md)."""
        if clear.fault != FaultCode.NONE:
            return f"fault code {codec.fault_name(clear.fault)} in a CLEAR"
        if verdict is SeqStatus.STALE or verdict is SeqStatus.REPEATED:
            return f"counter {clear.counter} does not move on"
        if self.host_state is None or self.safety.host_lost:
            return "no live host heartbeat"
        last = self.challenge
        echoed = self._beats - 1 if clear.challenge == last else self._beats - 2
        if echoed < self._burned or clear.challenge != echoed & _SEQ_MASK:
            return f"challenge {clear.challenge} is not a live heartbeat counter ({last})"
        if self._evidence.active(self.counters.syncs):  # another sender, e.g. guessing fast
            return "another sender within the last sequence window"
        return None

    def _cause_present(self) -> str | None:
        """What still holds a latched FAULT of the node's own (a CLEAR leaves it only then)."""
        if self.safety.state != NodeState.FAULT:
            return None
        if self.safety.fault == FaultCode.ENVELOPE and self._outside:
            return "a finger is still beyond the node's envelope"
        return None

    def _on_host_heartbeat(self, data: bytes, now: float) -> None:
        try:
            beat = codec.decode_heartbeat(data)
        except FrameError:
            self.counters.bad_frames += 1
            return
        counters = self._host_counters
        status = counters.classify(beat.counter)
        if status == SeqStatus.STALE and self.safety.host_lost:
            counters.reset()  # a host that restarted counts anew; a frozen one stays REPEATED
            status = counters.classify(beat.counter)
        if status in (SeqStatus.STALE, SeqStatus.REPEATED):
            self.counters.host_heartbeats_stale += 1
            if not self.safety.host_lost:
                self._suspect("host heartbeat out of sequence")
            return
        self.counters.host_heartbeats += 1
        if self.safety.host_heartbeat(now):
            self._log.info("host_heartbeat_resumed")
        if beat.state != self.host_state:
            self.host_state = beat.state
            self._log.info("host_state", state=beat.state.name, fault=codec.fault_name(beat.fault))
        if self.safety.host_state(beat.state in _HOST_FAULTED):
            self.counters.host_faults += 1
            self._coils_off()

    def _on_foreign(self, data: bytes, now: float) -> None:  # noqa: ARG002 - handler signature
        self.counters.foreign_frames += 1
        self._suspect("a frame on the node's own identifier")

    # -- safety actions --------------------------------------------------------------------------
    def _drive(self, cmd: CoilCommand, now: float) -> None:
        """Hold ``cmd``; a coil's on-time runs from the command that switched it on."""
        self.sim.write(cmd)
        coil, level = cmd.coil, cmd.force_fraction
        on_coil, since = self._on_coil, self._on_since
        for f in range(N_FINGERS):
            c = coil[f] if level[f] > 0.0 else 0
            if c != on_coil[f]:
                on_coil[f] = c
                since[f] = now
        self._check_duty(now)

    def _check_duty(self, now: float) -> None:
        """The node's coil duty limit: a coil held on for ``max_coil_on_s`` latches FAULT."""
        on_coil, since = self._on_coil, self._on_since
        for f in range(N_FINGERS):
            if on_coil[f] and now - since[f] >= self.max_coil_on_s:
                coil, on_s = on_coil[f], now - since[f]
                self._latch(
                    FaultCode.COIL_DUTY,
                    finger=f,
                    coil=coil,
                    on_s=round(on_s, 3),
                    limit_s=self.max_coil_on_s,
                )
                return

    def _coils_off(self) -> None:
        self.sim.write(self._off)
        self._release_coils()

    def _forget_tilt(self) -> None:
        """No previous sample (a fresh plant): the next envelope check has no rate."""
        last = self._last_tilt
        for i in range(len(last)):
            last[i] = math.nan

    def _release_coils(self) -> None:
        on_coil = self._on_coil
        on_coil[0] = on_coil[1] = on_coil[2] = 0

    def _suspect(self, what: str) -> None:
        """One piece of evidence of a foreign sender; too many latch FAULT (SEQUENCE)."""
        w = self._evidence
        if w.add(self.counters.syncs) and not self.safety.latched:  # a latch keeps its reason
            self._latch(
                FaultCode.SEQUENCE,
                last=what,
                events=w.max_events,
                window_ticks=w.window,
            )

    def _latch(self, fault: FaultCode, **why: Any) -> None:
        """A fault of the node's own: coils off, FAULT latched, logged once, ESTOP_NODE sent."""
        self._coils_off()
        if self.safety.latch_fault(fault):
            self.counters.limit_faults += 1
            self._clear_refusal_logged = False
            self._log.error("node_fault", fault=fault.name, coils="off", **why)
            self._send_estop_node()

    def _timed_out(self, fault: FaultCode) -> None:
        self._coils_off()
        if fault == FaultCode.COMMAND_TIMEOUT:
            self.counters.command_timeouts += 1
        else:  # the host is gone: its next SYNC and ESTOP frames start new sequences
            self.counters.host_timeouts += 1
            self._sync_seqs.reset()
            self._answered[:] = (-1, -1)
            self._estop_counters.reset()
        self._log.warning("timeout", fault=fault.name, coils="off")

    def _plant_fault(self, code: str, message: str) -> None:
        self.counters.plant_faults += 1
        self._plant_failed = True
        self._coils_off()
        if self.safety.plant_fault(FaultCode.INTERNAL):
            self._clear_refusal_logged = False
            self._log.error("plant_fault", code=code, error=message, coils="off")
            self._send_estop_node()

    # -- frames out ------------------------------------------------------------------------------
    def _heartbeat(self, now: float) -> None:
        s = self.safety
        payload = codec.encode_heartbeat(
            s.state, int(s.fault), self._heartbeat_counter, self.sequence_errors
        )
        self._send(HEARTBEAT_NODE.frame_id, payload)
        self._heartbeat_counter = (self._heartbeat_counter + 1) & _SEQ_MASK
        self._beats += 1
        if s.state == NodeState.FAULT:  # a local cause: repeated while it is latched
            self._send_estop_node()
        self._next_heartbeat += self.heartbeat_period_s
        if self._next_heartbeat <= now:  # late by a period or more: no burst to catch up
            self._next_heartbeat = now + self.heartbeat_period_s

    def _send_estop_node(self) -> None:
        payload = codec.encode_estop(EStopAction.STOP, int(self.safety.fault), self._estop_counter)
        self._estop_counter = (self._estop_counter + 1) & _SEQ_MASK
        self._send(ESTOP_NODE.frame_id, payload)

    def _send(self, frame_id: int, payload: bytes, *, fd: bool = False) -> None:
        msg = can.Message(
            arbitration_id=frame_id,
            data=payload,
            is_extended_id=False,
            is_fd=fd,
            bitrate_switch=fd,
            check=False,
        )
        try:
            self._send_frame(msg)
        except (can.CanError, OSError) as exc:
            self.counters.send_errors += 1
            if not self._send_failing:  # once per outage: the next frame sent ends it
                self._send_failing = True
                self._log.error("send_failed", frame_id=hex(frame_id), error=str(exc))
            return
        self.counters.sent += 1
        if self._send_failing:
            self._send_failing = False
            self._log.info("send_resumed", failed=self.counters.send_errors)

    # -- logging ---------------------------------------------------------------------------------
    def _note_state(self, cause: str) -> None:
        """Log a change of state or fault code (nothing when neither changed)."""
        s = self.safety
        was_state, was_fault = self._logged
        if (s.state, s.fault) == self._logged:
            return
        self._logged = (s.state, s.fault)
        log = self._log.info if s.fault == FaultCode.NONE else self._log.warning
        log(
            "node_state",
            state=s.state.name,
            fault=s.fault.name,
            was=was_state.name,
            was_fault=was_fault.name,
            cause=cause,
        )

    def _figures(self) -> dict[str, Any]:
        c = self.counters
        return {
            "state": self.safety.state.name,
            "fault": self.safety.fault.name,
            "ticks": self.sim.ticks,
            "plant_time_s": round(self.sim.time_s, 6),
            "sequence_errors": self.sequence_errors,
            "ignored": c.ignored,
            **asdict(c),
        }


def serve(
    node: GripperNode,
    bus: can.BusABC,
    *,
    should_stop: Callable[[], bool] = lambda: False,
    estop_pressed: Callable[[], bool] = lambda: False,
    duration_s: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    max_wait_s: float = MAX_WAIT_S,
) -> None:
    """Run ``node`` on ``bus`` until ``should_stop()`` or ``duration_s`` [s]; then stop it.

    ``estop_pressed()`` True: the node's e-stop button was pressed (``local_estop``).

    Each wait for a frame lasts until the node's next deadline (at most ``max_wait_s``),
    so a watchdog trips within the receive call's wake-up latency of its deadline.  No
    exception from a frame crosses the loop: it latches FAULT with the coils off.
    """
    t0 = clock()
    until = math.inf if duration_s is None else t0 + duration_s
    node.start(t0)
    try:
        while not should_stop():
            now = clock()
            if now >= until:
                break
            wait = min(node.next_deadline(), until, now + max_wait_s) - now
            try:
                msg = bus.recv(max(wait, 0.0))
            except can.CanError as exc:
                node.bus_error(exc)
                time.sleep(max_wait_s)
                msg = None
            now = clock()
            if estop_pressed():
                node.local_estop()
            if msg is not None:
                try:
                    node.handle(msg, now)
                except Exception as exc:  # no exception crosses the loop (STYLE.md)
                    node.internal_fault(exc)
            node.poll(now)
    finally:
        node.stop(clock())
