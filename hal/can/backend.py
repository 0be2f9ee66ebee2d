"""The ``can`` backend: the gripper's electronics (the node) behind a python-can bus.

``read`` sends SYNC and collects the tick's LVDT frames, ``write`` sends the COMMAND; the
heartbeats, the e-stop and its CLEAR, what counts as a tick's answer and the HAL fault
codes it raises are those of docs/can-protocol.md; ``diagnostics()`` reports its counters
with the bus state and the node's.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterable
from typing import Any, ClassVar, Final, cast

import can

from hal.backend import Backend, BackendContext, Diagnostics
from hal.can.bus import BusOpenError, open_bus
from hal.can.bus_state import BusState, reported_state, state_after, worse
from hal.can.codec import (
    EvidenceWindow,
    decode_lvdt_all,
    decode_lvdt_finger,
    fault_name,
    seq_age,
)
from hal.can.config import CanConfig
from hal.can.counters import CanCounters, NodeStatus
from hal.can.error_frames import count_error_frame
from hal.can.link import CanLink, bus_error
from hal.can.protocol import (
    ESTOP_GRIPPERD,
    HEARTBEAT_GRIPPERD,
    LAYOUTS,
    SEQ_MODULUS,
    STATUS_LVDT_INVALID,
    STATUS_STATE_SHIFT,
    EStopAction,
    FaultCode,
    FrameId,
    NodeState,
)
from hal.can.watch import RELAYED, NodeWatch
from hal.errors import HalError, HalFault, HalFaultError, HalTimeoutError
from hal.types import CoilCommand, Measurement

BusFactory = Callable[[CanConfig, Iterable[int]], can.BusABC]
"""Opens the bus: ``(hal.can section, identifiers to receive) -> bus`` (``open_bus``)."""

_SEQ_MASK: Final = SEQ_MODULUS - 1
#: Largest lag of a seq that counts as stale (an earlier tick); more is ahead of us.
_STALE_MAX_AGE: Final = SEQ_MODULUS // 2 - 1
#: Most frames one ``service`` call takes in (a flooded bus must not hold it forever).
SERVICE_MAX_FRAMES: Final = 1000
#: How long ``close`` keeps retrying a coils-off COMMAND the send buffer had no room for.
CLOSE_RETRY_S: Final = 0.05
#: Consecutive ticks the node may answer IDLE while gripperd commands it (its first
#: answer after gripperd's first command is ACTIVE: the node takes frames in order).
IDLE_TICKS: Final = 3
#: Node heartbeats still reporting FAULT or ESTOP after which ``clear_estop`` repeats.
CLEAR_RETRIES: Final = 3
#: Interfaces whose receive timestamps are the wall clock (``time.time``): SocketCAN's
#: kernel timestamps (CLOCK_REALTIME), python-can's ``virtual`` stamps at send time.
WALL_CLOCK_TIMESTAMPS: Final = frozenset({"socketcan", "virtual"})
_HEARTBEAT_NODE: Final = int(FrameId.HEARTBEAT_NODE)
_ESTOP_NODE: Final = int(FrameId.ESTOP_NODE)
#: The states below ACTIVE (BOOT, IDLE) as bits of a tick's state set.
_BELOW_ACTIVE: Final = (1 << int(NodeState.ACTIVE)) - 1
_FAULT: Final = int(NodeState.FAULT)
_MAX_STATE: Final = int(max(NodeState))

#: The daemon's supervisor faults (``gripperd.safety.supervisor.Fault`` values) as wire
#: codes for gripperd's heartbeat; ``hal`` is the backend's own fault (``_hal_code``).
SUPERVISOR_FAULT_CODES: Final[dict[str, FaultCode]] = {
    "measurement_stale": FaultCode.LVDT_TIMEOUT,
    "measurement_invalid": FaultCode.LVDT_INVALID,
    "measurement_range": FaultCode.LVDT_IMPLAUSIBLE,
    "measurement_inconsistent": FaultCode.LVDT_IMPLAUSIBLE,
    "measurement_jump": FaultCode.LVDT_IMPLAUSIBLE,
    "envelope": FaultCode.ENVELOPE,
    "coil_duty": FaultCode.COIL_DUTY,
    "overrun": FaultCode.LOOP_OVERRUN,
    "stall": FaultCode.LOOP_OVERRUN,
    "external": FaultCode.INTERNAL,
}
#: The backend's own fault codes as wire codes (``node_*`` relay the node's code).
HAL_FAULT_CODES: Final[dict[HalFault, FaultCode]] = {
    HalFault.BUS_OFF: FaultCode.BUS_ERROR,
    HalFault.BUS_ERROR: FaultCode.BUS_ERROR,
    HalFault.BUS_OPEN: FaultCode.BUS_ERROR,
    HalFault.HEARTBEAT_TIMEOUT: FaultCode.HEARTBEAT_TIMEOUT,
    HalFault.SEQUENCE: FaultCode.SEQUENCE,
    HalFault.LVDT_CONFLICT: FaultCode.SEQUENCE,
    HalFault.NODE_IDLE: FaultCode.COMMAND_TIMEOUT,
    HalFault.NODE_COMMAND_TIMEOUT: FaultCode.COMMAND_TIMEOUT,
    HalFault.ESTOP: FaultCode.ESTOP_REMOTE,
}


class CanBackend(Backend):
    """The gripper's node on a CAN bus; see the module's docstring."""

    name: ClassVar[str] = "can"
    config_class: ClassVar[type[Any] | None] = CanConfig
    _estop_fault: int | None  # the STOP asserted by ``estop``, its reason
    _reported: int | None  # the daemon's latched fault (``report_fault``), its wire code
    _own: int | None  # a fault this backend raised for itself (bus-off, heartbeat loss)
    # The rest of a session's state (``_forget_session``):
    _seq: int
    _syncs: int  # SYNCs sent (or dropped) this session: the evidence window's clock
    _rogue_seq: int  # the seq of the last SYNC gripperd did not send (seen or answered), or -1
    _rogue_answers: int  # LVDT frames that answered it so far (one per frame id is no news)
    _sync_sent_at: float  # wall clock just before this tick's SYNC was sent
    _state: NodeState
    _fault: int
    _reported_estop: bool
    _active: bool  # a write happened since the last reset edge
    _commanding: bool  # the last write went out while ACTIVE
    _idle_ticks: int
    _clear_retries: int
    _estop_counter: int
    _heartbeat_counter: int
    _heartbeat_due: float

    def __init__(
        self,
        can_config: CanConfig,
        counts_per_m: float,
        *,
        read_timeout_s: float = 0.01,
        startup_grace_s: float | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        bus_factory: BusFactory = open_bus,
    ) -> None:
        """A backend for the ``hal.can`` section, LVDT counts of ``1/counts_per_m`` m.

        ``startup_grace_s`` (default ``node_timeout_s``): how long after ``open`` the
        node's first heartbeat may take.  ``clock``: monotonic seconds, for the heartbeat
        schedule, the watchdogs and the read deadline.  ``wall_clock``: the clock of the
        frames' receive timestamps, read just before each SYNC is sent (interfaces in
        ``WALL_CLOCK_TIMESTAMPS`` only).  ``bus_factory``: opens the bus.
        """
        super().__init__(read_timeout_s)
        if not (counts_per_m > 0.0 and math.isfinite(counts_per_m)):
            raise ValueError(f"counts_per_m must be a finite number > 0, got {counts_per_m}")
        if startup_grace_s is not None and not startup_grace_s >= 0.0:
            raise ValueError(f"startup_grace_s must be >= 0, got {startup_grace_s}")
        problems = can_config.validate()
        if problems:
            raise ValueError("; ".join(f"hal.can.{key}: {msg}" for key, msg in problems))
        self.config = can_config
        self.layout = LAYOUTS[can_config.layout]
        self.counters = CanCounters()
        grace_s = can_config.node_timeout_s if startup_grace_s is None else startup_grace_s
        self._watch = NodeWatch(self.counters, can_config.node_timeout_s, grace_s)
        #: The node as last heard (heartbeats, LVDT status).
        self.node: NodeStatus = self._watch.status
        self._m_per_count = 1.0 / counts_per_m
        self._clock = clock
        self._wall_clock = wall_clock
        self._check_rx_time = can_config.interface in WALL_CLOCK_TIMESTAMPS
        self._bus_factory = bus_factory
        self._link: CanLink | None = None
        self._finger_of = {spec.frame_id: f for f, spec in enumerate(self.layout.lvdt)}
        n_lvdt = len(self.layout.lvdt)
        self._n_lvdt = n_lvdt  # LVDT frames per tick: the node's answer to one SYNC
        self._all_pending = (1 << n_lvdt) - 1
        self._lvdt_length = self.layout.lvdt[0].length
        self._seq_offset = self._lvdt_length - 2  # every LVDT frame ends in seq, status
        self._fd = self.layout.fd
        #: gripperd's own identifiers: received, a frame on one is another sender's.
        self._own_ids = frozenset(
            (
                self.layout.sync.frame_id,
                self.layout.command.frame_id,
                HEARTBEAT_GRIPPERD.frame_id,
                ESTOP_GRIPPERD.frame_id,
            )
        )
        self._evidence = EvidenceWindow(
            can_config.sequence_max_errors, can_config.sequence_window_ticks
        )
        self._heartbeat_period = can_config.heartbeat_period_s
        #: How overdue the heartbeat must be before ``read`` sends it (``write`` would).
        self._read_heartbeat_slack = 0.5 * can_config.heartbeat_period_s
        # The LVDT frames taken for this tick and the previous one, per finger (a late
        # copy must equal the frame taken); two lists swapped per tick, no allocation.
        self._taken: list[can.Message | None] = [None] * n_lvdt
        self._taken_before: list[can.Message | None] = [None] * n_lvdt
        self._nothing_taken: tuple[None, ...] = (None,) * n_lvdt
        self._tick_states = 0  # bit s set: a frame of this tick said NodeState s
        self._sequence_what = ""
        self._last_raised: HalFault | None = None
        self._bus_state = BusState.ERROR_ACTIVE  # as the error frames tell it
        self._forget_session()

    @classmethod
    def create(cls, section: Any, context: BackendContext) -> CanBackend:
        """The link of ``hal.can`` (``CanConfig``), LVDT counts of the context's finger."""
        return cls(section, context.finger.lvdt_counts_per_m, read_timeout_s=context.read_timeout_s)

    # -- what the daemon reads and does --------------------------------------------------------
    @property
    def seq(self) -> int:
        """The current tick's sequence number (of the last SYNC sent)."""
        return self._seq

    @property
    def state(self) -> NodeState:
        """gripperd's state as its heartbeat reports it."""
        return self._state

    @property
    def fault(self) -> int:
        """gripperd's fault code as its heartbeat reports it."""
        return self._fault

    @property
    def startup_grace_s(self) -> float:
        """How long after ``open`` the node's first heartbeat may take [s]."""
        return self._watch.startup_grace_s

    @property
    def bus_state(self) -> BusState | None:
        """The controller's error state (``hal.can.bus_state``); None while closed."""
        link = self._link
        if link is None:
            return None
        return worse(self._bus_state, reported_state(link.bus))

    def diagnostics(self) -> Diagnostics:
        """The link, the bus state, the node as last heard, gripperd's heartbeat, and
        every counter (``CanCounters``); docs/control-protocol.md, ``diagnostics``."""
        node = self.node
        bus_state = self.bus_state
        out: dict[str, int | float | str | bool] = {
            "interface": self.config.interface,
            "channel": self.config.channel,
            "bus_state": "closed" if bus_state is None else str(bus_state),
            "node_state": node.state_name.lower(),
            "node_fault": node.fault_name.lower(),
            "host_state": self._state.name.lower(),
            "host_fault": fault_name(self._fault).lower(),
            "estop_asserted": self.estop_asserted,
        }
        out.update(self.counters.as_dict())
        return out

    @property
    def estop_asserted(self) -> bool:
        """Whether ``estop`` asserts a stop (repeated until ``clear_estop``)."""
        return self._estop_fault is not None

    def estop(self, fault: int = FaultCode.ESTOP_LOCAL) -> bool:
        """Send ESTOP_GRIPPERD STOP now and every heartbeat period until ``clear_estop``.

        The node drops every coil and latches ESTOP; ``fault`` says why (the default: an
        operator's stop).  Returns whether the frame went out (False: the send buffer was
        full; it is repeated with the next heartbeat).
        """
        self._require_open()
        self._estop_fault = int(fault)
        self._update_state()
        return self._send_estop(EStopAction.STOP, int(fault))

    def clear_estop(self) -> bool:
        """Send ESTOP_GRIPPERD CLEAR: the reset edge of the node's latched FAULT or ESTOP.

        An operator's decision: gripperd never sends it by itself.  It echoes the node's
        challenge (the counter of its last heartbeat) and is repeated with each of the
        next ``CLEAR_RETRIES`` node heartbeats still reporting FAULT or ESTOP.  Stops
        repeating a STOP and forgets the faults this backend raised for itself; a fault
        the daemon reported stays until ``report_fault(None)``.  Returns whether the
        frame went out.
        """
        self._require_open()
        self._estop_fault = None
        self._own = None
        self._active = False
        self._update_state()
        self._clear_retries = CLEAR_RETRIES
        return self._send_clear()

    def report_fault(self, fault: str | None, *, estop: bool = False) -> None:
        """The daemon latched ``fault`` (a supervisor fault code), or reset (None).

        gripperd's heartbeat then says FAULT (ESTOP for an e-stop) with the wire code of
        ``fault`` (``SUPERVISOR_FAULT_CODES``; for ``hal`` the code of what this backend
        raised), and goes out at once, so the node drops its coils within a frame.  Never
        raises: a bus too broken to send it is the tick's to report.
        """
        if fault is None:
            self._reported = None
            self._reported_estop = False
            self._own = None
            self._active = False
        else:
            self._reported = int(self._wire_code(fault, estop))
            self._reported_estop = estop
        self._update_state()
        if self._link is not None:
            now = self._clock()
            self._heartbeat_due = now
            sent = self.counters.heartbeats_sent
            with contextlib.suppress(HalFaultError):  # the bus is down: the tick says so
                self._send_heartbeat(now)
            if self.counters.heartbeats_sent == sent:  # failed or dropped: the next write
                self._heartbeat_due = now

    def service(self, timeout_s: float = 0.0) -> None:
        """Outside the tick: take in what arrived, send the heartbeat if due, check health.

        For a daemon that keeps the link open without ticking (coils held off after a
        fault, waiting for an operator): without reads and writes nothing else sends the
        heartbeat.  Waits up to ``timeout_s`` for the first frame; LVDT frames are late
        answers here (``lvdt_stale``).  Raises ``HalFaultError`` as ``read`` does.
        """
        link = self._require_open()
        try:
            self._service(link, timeout_s)
        except HalFaultError as exc:
            self._last_raised = exc.code
            raise

    def _service(self, link: CanLink, timeout_s: float) -> None:
        clock = self._clock
        deadline = clock() + timeout_s
        recv = link.bus.recv
        finger_of = self._finger_of
        try:
            for _ in range(SERVICE_MAX_FRAMES):
                msg = recv(max(0.0, deadline - clock()))
                if msg is None:
                    break
                if msg.arbitration_id in finger_of and not (
                    msg.is_error_frame or msg.is_extended_id
                ):
                    self.counters.lvdt_stale += 1
                else:
                    self._dispatch(msg)
        except can.CanError as exc:
            raise bus_error(exc, "receive") from exc
        now = clock()
        if now >= self._heartbeat_due:
            self._send_heartbeat(now)
        self._check_health(now)

    # -- Backend --------------------------------------------------------------------------------
    def _open(self) -> None:
        bus = self._open_bus()
        try:
            self._link = CanLink(bus, self.layout, self.counters)
            now = self._clock()
            self._reset_session(now)
            self._send_heartbeat(now)
        except BaseException:
            self._link = None
            bus.shutdown()
            raise

    def _read(self, out: Measurement, timeout_s: float) -> bool:
        try:
            return self._tick_read(out, timeout_s)
        except HalFaultError as exc:
            self._last_raised = exc.code
            raise

    def _tick_read(self, out: Measurement, timeout_s: float) -> bool:
        link = self._link
        assert link is not None  # the base class checked is_open
        now = self._clock()
        if now >= self._heartbeat_due + self._read_heartbeat_slack:  # writes have stopped
            self._send_heartbeat(now)
        seq = (self._seq + 1) & _SEQ_MASK
        sent_at = self._wall_clock() if self._check_rx_time else -math.inf
        sent = link.send_sync(seq)  # a bus error raises: no tick, seq unchanged
        self._seq = seq
        self._syncs += 1  # the clock of the foreign-sender evidence
        self._sync_sent_at = sent_at
        taken = self._taken_before  # this tick's frames go where the oldest were
        self._taken_before = self._taken
        self._taken = taken
        taken[:] = self._nothing_taken  # in place, no allocation
        if not sent:
            self.counters.timeouts += 1
            self._check_health(now)
            raise HalTimeoutError("SYNC dropped: the CAN send buffer is full")
        try:
            done = self._receive(link.bus, out, seq, now, timeout_s)
        except can.CanError as exc:
            raise bus_error(exc, "receive") from exc
        self._check_health(now)
        if done:
            if self._commanding and self._tick_states & _BELOW_ACTIVE:
                self._node_not_following()
            else:
                self._idle_ticks = 0
        return done

    def _write(self, command: CoilCommand) -> None:
        try:
            self._tick_write(command)
        except HalFaultError as exc:
            self._last_raised = exc.code
            raise

    def _tick_write(self, command: CoilCommand) -> None:
        link = self._link
        assert link is not None  # the base class checked is_open
        link.send_command(self._seq, command)
        now = self._clock()
        if now >= self._heartbeat_due:
            self._send_heartbeat(now)
        if not self._active:
            self._active = True
            self._update_state()
        self._commanding = self._state is NodeState.ACTIVE

    def _close(self) -> None:
        """After the base class's coils-off ``write``: make sure it went out, release."""
        link, self._link = self._link, None
        if link is None:
            return
        try:
            if link.command_dropped:
                link.resend_command(CLOSE_RETRY_S)
        except HalFaultError:
            pass  # the bus failed: nothing more can be sent, the node's timeout acts
        finally:
            link.shutdown()

    # -- one tick's answer ------------------------------------------------------------------------
    def _receive(
        self, bus: can.BusABC, out: Measurement, seq: int, now: float, timeout_s: float
    ) -> bool:
        """Receive until every LVDT frame of ``seq`` is in ``out``; False ``timeout_s``
        after ``now``.  The clock is read only between frames while some are pending
        (wherever ``clock_gettime`` is a system call, as on UML, each read costs ~20 us).
        """
        clock = self._clock
        recv = bus.recv
        finger_of = self._finger_of
        pending = self._all_pending
        deadline = now + timeout_s
        remaining = timeout_s
        self._tick_states = 0
        while remaining > 0.0:
            msg = recv(remaining)
            if msg is not None:
                finger = finger_of.get(msg.arbitration_id)
                if finger is None or msg.is_error_frame or msg.is_extended_id:
                    self._dispatch(msg)
                else:
                    pending = self._lvdt(msg, finger, seq, pending, out)
                    if not pending:
                        out.seq = seq
                        self.counters.ticks += 1
                        self.node.lvdt_state = self._tick_states.bit_length() - 1  # worst
                        return True
            remaining = deadline - clock()
        counters = self.counters
        counters.timeouts += 1
        counters.lvdt_missing += pending.bit_count()
        if self._tick_states:  # what did arrive still tells the node's state
            self.node.lvdt_state = self._tick_states.bit_length() - 1
        return False

    def _lvdt(self, msg: can.Message, finger: int, seq: int, pending: int, out: Measurement) -> int:
        """Take an LVDT frame of ``finger`` if it is this tick's answer and still pending."""
        data = msg.data
        if len(data) != self._lvdt_length:
            self.counters.wrong_length += 1
            return pending
        received = data[self._seq_offset]
        if received != seq:  # peeked before decoding: out stays intact
            self._other_tick(msg, finger, seq, received)
            return pending
        if msg.timestamp < self._sync_sent_at:  # queued before the SYNC: no answer to it
            self.counters.lvdt_early += 1
            self._rogue_answer(received, "an LVDT frame received before its SYNC was sent")
            return pending
        bit = 1 << finger
        if not pending & bit:  # a second frame for this finger and tick
            self._second_copy(msg, self._taken[finger], finger, seq)
            return pending
        payload = cast(bytes, data)  # bytearray: struct reads it in place, no copy
        if self._fd:
            status = decode_lvdt_all(payload, out, self._m_per_count)[1]
        else:
            status = decode_lvdt_finger(payload, finger, out, self._m_per_count)[1]
        self._taken[finger] = msg
        out.t_s = msg.timestamp
        if status & STATUS_LVDT_INVALID:
            self.counters.lvdt_invalid += 1
        state = status >> STATUS_STATE_SHIFT
        if state > _MAX_STATE:
            self.counters.bad_payload += 1
        else:
            self._tick_states |= 1 << state
        return pending & ~bit

    def _other_tick(self, msg: can.Message, finger: int, seq: int, received: int) -> None:
        """An LVDT frame of another tick: a late answer (a copy of the last tick's must
        equal the frame taken), or one answering a SYNC gripperd has not sent."""
        age = seq_age(seq, received)
        if age == 1 and self._taken_before[finger] is not None:
            self._second_copy(msg, self._taken_before[finger], finger, received)
            return
        if age <= _STALE_MAX_AGE:
            self.counters.lvdt_stale += 1
            return
        self.counters.lvdt_ahead += 1
        self._rogue_answer(received, "an LVDT frame answering a SYNC gripperd did not send")

    def _rogue_answer(self, seq: int, what: str) -> None:
        """An LVDT frame answering a SYNC gripperd did not send: the node's answer to one
        (as many frames as it sends a tick) is one piece, none if that SYNC is the last
        foreign one seen."""
        if seq == self._rogue_seq and self._rogue_answers < self._n_lvdt:
            self._rogue_answers += 1
            return
        self._rogue_seq = seq
        self._rogue_answers = 1
        self._suspect(what)

    def _second_copy(
        self, msg: can.Message, taken: can.Message | None, finger: int, seq: int
    ) -> None:
        """A second frame for ``finger`` and tick ``seq``: harmless if it equals the one
        taken, a fault if not (two senders: which one is the node is unknown)."""
        if taken is None or taken.data == msg.data:
            self.counters.lvdt_repeated += 1
            return
        self.counters.lvdt_conflicts += 1
        raise HalFaultError(
            HalFault.LVDT_CONFLICT,
            f"two different {self.layout.lvdt[finger].name} frames for tick {seq}: "
            f"{bytes(taken.data).hex()} and {bytes(msg.data).hex()}",
        )

    # -- everything else that arrives -------------------------------------------------------------
    def _dispatch(self, msg: can.Message) -> None:
        """Error frames, the node's heartbeat and e-stop, other senders' frames on
        gripperd's own identifiers; anything else is unknown."""
        if msg.is_error_frame:
            self._bus_state = state_after(msg, self._bus_state)
            if count_error_frame(msg, self.counters):
                fault = HalFaultError(
                    HalFault.BUS_OFF,
                    f"the CAN controller is bus-off (error frame {msg.arbitration_id:#x})",
                )
                raise self._own_fault(fault, FaultCode.BUS_ERROR)
            return
        frame_id = msg.arbitration_id
        if msg.is_extended_id:
            self.counters.unknown_id += 1
        elif frame_id == _HEARTBEAT_NODE:
            self._node_heartbeat(msg)
        elif frame_id == _ESTOP_NODE:
            self._watch.estop(msg)
        elif frame_id in self._own_ids:
            self._foreign(msg)
        else:
            self.counters.unknown_id += 1

    def _node_heartbeat(self, msg: can.Message) -> None:
        counters = self.counters
        accepted = counters.node_heartbeats
        rise = self._watch.heartbeat(msg, self._clock())
        if rise:  # one piece, whatever the rise (docs/can-protocol.md, Foreign senders)
            counters.node_sequence_errors += rise
            self._suspect("the node's SeqErrors rose")
        if counters.node_heartbeats == accepted or not self._clear_retries:
            return
        if self.node.state >= _FAULT:  # still latched: the challenge has moved on
            self._clear_retries -= 1
            self._send_clear()
        else:
            self._clear_retries = 0

    def _foreign(self, msg: can.Message) -> None:
        """A frame on one of gripperd's own identifiers: another sender's (or our echo)."""
        link = self._link
        own_echo = self.config.receive_own_messages and link is not None
        if own_echo and link is not None and link.sent_data(msg.arbitration_id) == msg.data:
            return  # our own frame, echoed
        self.counters.foreign_frames += 1
        if msg.arbitration_id == self.layout.sync.frame_id and len(msg.data) == 1:
            self._rogue_seq = msg.data[0]  # the node answers it: those frames are no news
            self._rogue_answers = 0
        self._suspect(f"a frame on gripperd's identifier {msg.arbitration_id:#05x}")

    def _suspect(self, what: str) -> None:
        """A piece of evidence of another sender; too many latch ``sequence``."""
        evidence = self._evidence
        was = evidence.tripped
        if evidence.add(self._syncs) and not was:
            self.counters.sequence_faults += 1
            self._sequence_what = what

    # -- health: the watchdog and the node's state ------------------------------------------------
    def _check_health(self, now: float) -> None:
        watch = self._watch
        if now > watch.deadline:
            raise self._own_fault(watch.timeout_fault(now), FaultCode.HEARTBEAT_TIMEOUT)
        node = self.node
        if node.state >= _FAULT or node.lvdt_state >= _FAULT:
            raise watch.node_fault()
        evidence = self._evidence
        if evidence.tripped and evidence.active(self._syncs):
            raise HalFaultError(
                HalFault.SEQUENCE,
                f"another sender on the bus: {evidence.max_events} signs of it within "
                f"{evidence.window:g} ticks (the last: {self._sequence_what})",
            )

    def _node_not_following(self) -> None:
        """A complete read said IDLE or BOOT while gripperd commands the node: a fault
        after ``IDLE_TICKS`` of them in a row (the node must be ACTIVE)."""
        states = self._tick_states
        self._idle_ticks += 1
        if self._idle_ticks < IDLE_TICKS:
            return
        node = self.node
        said = node.fault_name if node.fault else "no reason yet"
        code = (
            HalFault.NODE_COMMAND_TIMEOUT
            if node.fault == FaultCode.COMMAND_TIMEOUT
            else HalFault.NODE_IDLE
        )
        raise HalFaultError(
            code,
            f"the node answers {NodeState((states & -states).bit_length() - 1).name} for "
            f"{self._idle_ticks} ticks "
            f"while gripperd commands it (its heartbeat says {said})",
        )

    def _own_fault(self, fault: HalFaultError, code: FaultCode) -> HalFaultError:
        """``fault``, after making gripperd's heartbeat report FAULT with ``code``."""
        if self._own is None:
            self._own = int(code)
            self._update_state()
        return fault

    # -- gripperd's state on the wire -------------------------------------------------------------
    def _update_state(self) -> None:
        """What gripperd's heartbeat says, from the stop asserted, the faults, the writes."""
        if self._estop_fault is not None:
            state, fault = NodeState.ESTOP, self._estop_fault
        elif self._reported is not None:
            state = NodeState.ESTOP if self._reported_estop else NodeState.FAULT
            fault = self._reported
        elif self._own is not None:
            state, fault = NodeState.FAULT, self._own
        elif self._active:
            state, fault = NodeState.ACTIVE, int(FaultCode.NONE)
        else:
            state, fault = NodeState.IDLE, int(FaultCode.NONE)
        self._state = state
        self._fault = fault
        if state is not NodeState.ACTIVE:
            self._commanding = False
            self._idle_ticks = 0

    def _wire_code(self, fault: str, estop: bool) -> FaultCode:
        """The wire code of the daemon's fault ``fault`` (an e-stop if ``estop``)."""
        raised = self._last_raised
        if estop:
            by_node = raised is not None and raised.is_estop
            if by_node and self._estop_fault is None:
                return FaultCode.ESTOP_REMOTE
            return FaultCode.ESTOP_LOCAL
        if fault != "hal":
            return SUPERVISOR_FAULT_CODES.get(fault, FaultCode.INTERNAL)
        if raised is None:
            return FaultCode.INTERNAL
        code = HAL_FAULT_CODES.get(raised)
        if code is not None:
            return code
        if raised in RELAYED and self.node.fault:
            try:
                return FaultCode(self.node.fault)
            except ValueError:
                return FaultCode.INTERNAL
        return FaultCode.INTERNAL

    # -- sending outside the tick ----------------------------------------------------------------
    def _send_heartbeat(self, now: float) -> None:
        link = self._link
        assert link is not None
        period = self._heartbeat_period
        due = self._heartbeat_due + period
        self._heartbeat_due = due if due > now else now + period  # late: restart the schedule
        self._heartbeat_counter = (self._heartbeat_counter + 1) & _SEQ_MASK
        counters = self.counters
        if link.send_heartbeat(
            self._state, self._fault, self._heartbeat_counter, counters.sequence_errors
        ):
            counters.heartbeats_sent += 1
        if self._estop_fault is not None:
            self._send_estop(EStopAction.STOP, self._estop_fault)

    def _send_clear(self) -> bool:
        sent = self._send_estop(EStopAction.CLEAR, int(FaultCode.NONE), self.node.counter)
        if sent:
            self.counters.clears_sent += 1
        return sent

    def _send_estop(self, action: EStopAction, fault: int, challenge: int = 0) -> bool:
        link = self._require_open()
        self._estop_counter = (self._estop_counter + 1) & _SEQ_MASK
        sent = link.send_estop(action, fault, self._estop_counter, challenge)
        if sent:
            self.counters.estops_sent += 1
        return sent

    # -- helpers ----------------------------------------------------------------------------------
    def _open_bus(self) -> can.BusABC:
        # The LVDT ids first: buses that filter in software (virtual) try them in order.
        ids = (*self.layout.lvdt_ids, _HEARTBEAT_NODE, _ESTOP_NODE, *sorted(self._own_ids))
        try:
            return self._bus_factory(self.config, ids)
        except BusOpenError as exc:
            raise HalFaultError(HalFault.BUS_OPEN, str(exc)) from exc

    def _require_open(self) -> CanLink:
        if self._link is None:
            raise HalError(f"{type(self).__name__} is not open")
        return self._link

    def _reset_session(self, now: float) -> None:
        """A fresh link: seq 0, nothing heard, IDLE, the first heartbeat due ``now``."""
        self._forget_session()
        self._heartbeat_due = now
        self._bus_state = BusState.ERROR_ACTIVE  # until an error frame says otherwise
        self._evidence.reset()
        self._taken[:] = self._nothing_taken
        self._taken_before[:] = self._nothing_taken
        self._watch.start(now)

    def _forget_session(self) -> None:
        """Seq 0, no stop asserted, no fault reported, IDLE, counters of our frames at 0."""
        self._seq = 0
        self._syncs = 0
        self._rogue_seq = -1
        self._rogue_answers = 0
        self._sync_sent_at = -math.inf
        self._estop_fault = None
        self._reported = None
        self._reported_estop = False
        self._own = None
        self._active = False
        self._commanding = False
        self._idle_ticks = 0
        self._clear_retries = 0
        self._estop_counter = 0
        self._heartbeat_counter = 0
        self._heartbeat_due = 0.0
        self._state = NodeState.IDLE
        self._fault = int(FaultCode.NONE)
        self._update_state()
