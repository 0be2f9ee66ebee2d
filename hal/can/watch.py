"""Watching the node: its heartbeat, its e-stop frames, and the watchdog on both.

``NodeWatch`` takes in the frames the node sends besides its LVDT answers and says when
the node is to be given up: no acceptable heartbeat for ``node_timeout_s`` (the first
one may take ``startup_grace_s`` after ``open``), the node in FAULT or ESTOP, or its
e-stop frame.  A heartbeat whose counter repeats or goes back (``SequenceTracker``:
STALE, REPEATED) is counted and ignored: a sender whose counter froze is as dead as a
silent one.  The rise of the node's SeqErrors between two accepted heartbeats is handed
back to the backend as evidence of a foreign sender (docs/can-protocol.md).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

from hal.can.codec import (
    FrameError,
    SeqStatus,
    SequenceTracker,
    decode_estop,
    decode_heartbeat,
    fault_name,
)
from hal.can.counters import CanCounters, NodeStatus
from hal.can.protocol import (
    ESTOP_LENGTH,
    HEARTBEAT_LENGTH,
    SEQ_MODULUS,
    EStopAction,
    FaultCode,
    NodeState,
)
from hal.errors import HalFault, HalFaultError

if TYPE_CHECKING:
    import can

#: A rise of the node's SeqErrors beyond this between two heartbeats is a restart of its
#: count (it went back), not errors: modulo 256, half the range.
_MAX_RISE = SEQ_MODULUS // 2
#: Reasons in an ESTOP_NODE STOP that make it an e-stop; any other is a node fault.
_STOP_REASONS = frozenset({FaultCode.NONE, FaultCode.ESTOP_LOCAL, FaultCode.ESTOP_REMOTE})
#: The node's fault codes (``FaultCode``) as the ``HalFault`` raised for them: NODE_<name>.
NODE_FAULTS: Final[dict[int, HalFault]] = {
    int(code): HalFault[f"NODE_{code.name}"] for code in FaultCode if code is not FaultCode.NONE
}
#: Every code that relays the node's own fault (its wire code is the node's).
RELAYED: Final = frozenset({*NODE_FAULTS.values(), HalFault.NODE_FAULT, HalFault.NODE_ESTOP})


def node_fault_code(fault: int) -> HalFault:
    """The ``HalFault`` for the node's fault code ``fault`` (``NODE_FAULT``: unknown)."""
    return NODE_FAULTS.get(fault, HalFault.NODE_FAULT)


class NodeWatch:
    """The node's status as heard, and the heartbeat watchdog's ``deadline``.

    ``deadline`` is on the backend's monotonic clock: past it, ``timeout_fault`` is due.
    """

    __slots__ = (
        "_errors_known",
        "_tracker",
        "counters",
        "deadline",
        "startup_grace_s",
        "status",
        "timeout_s",
    )

    def __init__(self, counters: CanCounters, timeout_s: float, startup_grace_s: float) -> None:
        self.counters = counters
        self.timeout_s = timeout_s
        self.startup_grace_s = startup_grace_s
        self.status = NodeStatus()
        self.deadline = 0.0
        self._tracker = SequenceTracker()
        self._errors_known = False

    def start(self, now: float) -> None:
        """A new link at ``now``: nothing heard yet, the first heartbeat due within grace."""
        self.status.reset()
        self._tracker.reset()
        self._errors_known = False
        self.deadline = now + self.startup_grace_s

    def heartbeat(self, msg: can.Message, now: float) -> int:
        """HEARTBEAT_NODE received at ``now``; the rise of the node's SeqErrors since the
        last accepted heartbeat (0 for the first, after a loss or a restart of the node's
        counter, or for a count gone back by more than half the range)."""
        counters = self.counters
        if len(msg.data) != HEARTBEAT_LENGTH:
            counters.wrong_length += 1
            return 0
        try:
            hb = decode_heartbeat(bytes(msg.data))
        except FrameError:
            counters.bad_payload += 1
            return 0
        tracker = self._tracker
        verdict = tracker.classify(hb.counter)
        if verdict is SeqStatus.STALE or verdict is SeqStatus.REPEATED:
            counters.node_heartbeat_stale += 1
            return 0
        if verdict is SeqStatus.LOST:
            counters.node_heartbeat_lost += tracker.missed
        elif verdict is SeqStatus.RESYNC:
            counters.node_restarts += 1
            self._errors_known = False  # a new node: its count starts again
        counters.node_heartbeats += 1
        if now > self.deadline:  # after a loss (a restart, perhaps): a new reference
            self._errors_known = False
        status = self.status
        rise = (hb.sequence_errors - status.sequence_errors) % SEQ_MODULUS
        if not self._errors_known or rise > _MAX_RISE:
            rise = 0
        self._errors_known = True
        status.state = int(hb.state)
        status.fault = hb.fault
        status.counter = hb.counter
        status.sequence_errors = hb.sequence_errors
        status.last_heartbeat_s = now
        self.deadline = now + self.timeout_s
        return rise

    def estop(self, msg: can.Message) -> None:
        """ESTOP_NODE received: a well-formed STOP raises ``HalFaultError``: ``estop`` for
        an e-stop (its reason NONE, ESTOP_LOCAL, ESTOP_REMOTE), ``node_<fault>`` for a
        fault of the node's own it announces (``node_leak``, ``node_sequence``, ...).

        A frame on that id that cannot be read is counted and ignored, like every
        malformed frame (and as the node treats ESTOP_GRIPPERD): a delivered CAN frame
        has passed its CRC, so a malformed one comes from a faulty sender or from garbage
        on the bus, not from noise, and a node that really stops says so within a tick in
        every LVDT frame's status byte (``node_estop``/``node_fault``).  A CLEAR from the
        node is ignored too: the reset edge is gripperd's alone.
        """
        counters = self.counters
        if len(msg.data) != ESTOP_LENGTH:
            counters.wrong_length += 1
            return
        try:
            stop = decode_estop(bytes(msg.data))
        except FrameError:
            counters.bad_payload += 1
            return
        if stop.action is not EStopAction.STOP:
            counters.bad_payload += 1
            return
        name = fault_name(stop.fault)
        if stop.fault in _STOP_REASONS:
            raise HalFaultError(HalFault.ESTOP, f"the node sent an e-stop ({name})")
        raise HalFaultError(node_fault_code(stop.fault), f"the node stopped with a fault ({name})")

    def timeout_fault(self, now: float) -> HalFaultError:
        """``HalFaultError("heartbeat_timeout")``, saying since when."""
        last = self.status.last_heartbeat_s
        if math.isnan(last):
            text = f"no heartbeat from the node within {self.startup_grace_s:g} s of open"
        else:
            text = f"no heartbeat from the node for {now - last:.3f} s"
        return HalFaultError(HalFault.HEARTBEAT_TIMEOUT, text)

    def node_fault(self) -> HalFaultError:
        """``HalFaultError(NODE_<fault>)`` for a node in FAULT or ESTOP (``NODE_FAULT`` or
        ``NODE_ESTOP`` until a heartbeat has said why)."""
        status = self.status
        if status.fault:
            code = node_fault_code(status.fault)
        elif status.worst_state == NodeState.ESTOP:
            code = HalFault.NODE_ESTOP
        else:
            code = HalFault.NODE_FAULT
        return HalFaultError(code, f"the node is in {status.state_name} ({status.fault_name})")
