"""What the ``can`` backend counts, and what it knows of the node: read by the daemon.

Nothing here is logged per tick: the backend increments plain integer attributes, the
daemon reads them (``CanCounters.as_dict``) when it reports its status.  Counters are
cumulative over the backend's life, across ``close``/``open``.
"""

from __future__ import annotations

from hal.can.codec import fault_name
from hal.can.protocol import FaultCode, NodeState

#: ``NodeStatus.state`` before the node has been heard.
STATE_UNKNOWN = -1


class CanCounters:
    """Event counts of one ``CanBackend``.

    Ticks: ``ticks`` completed reads, ``timeouts`` reads without a complete answer.

    Received frames that were ignored: ``unknown_id`` (an identifier gripperd does not
    receive, or an extended one), ``wrong_length`` (a known identifier with the wrong
    payload length, remote frames included), ``bad_payload`` (right length, a value the
    protocol does not define: unknown node state, ESTOP action CLEAR from the node).

    LVDT frames (per frame): ``lvdt_stale`` (the seq of an earlier tick: a late answer),
    ``lvdt_repeated`` (an identical copy of a frame already taken for this tick),
    ``lvdt_ahead`` (a seq gripperd has not sent yet: another master on the bus or a
    confused node), ``lvdt_early`` (this tick's seq, received before its SYNC was sent:
    not an answer), ``lvdt_conflicts`` (a second, different frame for a finger and tick,
    or a late one differing from the frame taken: a fault), ``lvdt_missing`` (frames still
    missing when a read timed out), ``lvdt_invalid`` (accepted frames flagged invalid,
    whose readings became NaN).

    Foreign senders: ``foreign_frames`` (frames on gripperd's own identifiers that it did
    not send: another master), ``node_sequence_errors`` (the rise of the node's SeqErrors),
    ``sequence_faults`` (times that evidence latched ``sequence``).

    Node heartbeats: ``node_heartbeats`` accepted, ``node_heartbeat_stale`` (repeated or
    older counter: ignored, it does not feed the watchdog), ``node_heartbeat_lost``
    (counter gaps), ``node_restarts`` (the counter restarted, see ``SequenceTracker``).

    Error frames (SocketCAN error classes, one frame may count in several):
    ``error_frames`` all of them, ``error_bus_off``, ``error_restarted`` (the controller
    left bus-off), ``error_controller`` (controller problems), ``error_passive`` (error
    passive or warning level reached), ``error_overflow`` (controller RX/TX overflow:
    frames were lost), ``error_ack`` (nobody acknowledged: the node is absent),
    ``error_protocol`` (protocol violations and bus errors), ``error_other`` (lost
    arbitration, transceiver, TX timeout).

    Transmission: ``tx_dropped`` frames dropped because the send buffer was full
    (ENOBUFS), ``heartbeats_sent``, ``estops_sent`` (STOP and CLEAR frames),
    ``clears_sent``.
    """

    __slots__ = (
        "bad_payload",
        "clears_sent",
        "error_ack",
        "error_bus_off",
        "error_controller",
        "error_frames",
        "error_other",
        "error_overflow",
        "error_passive",
        "error_protocol",
        "error_restarted",
        "estops_sent",
        "foreign_frames",
        "heartbeats_sent",
        "lvdt_ahead",
        "lvdt_conflicts",
        "lvdt_early",
        "lvdt_invalid",
        "lvdt_missing",
        "lvdt_repeated",
        "lvdt_stale",
        "node_heartbeat_lost",
        "node_heartbeat_stale",
        "node_heartbeats",
        "node_restarts",
        "node_sequence_errors",
        "sequence_faults",
        "ticks",
        "timeouts",
        "tx_dropped",
        "unknown_id",
        "wrong_length",
    )

    def __init__(self) -> None:
        self.ticks = 0
        self.timeouts = 0
        self.unknown_id = 0
        self.wrong_length = 0
        self.bad_payload = 0
        self.lvdt_stale = 0
        self.lvdt_repeated = 0
        self.lvdt_ahead = 0
        self.lvdt_early = 0
        self.lvdt_conflicts = 0
        self.lvdt_missing = 0
        self.lvdt_invalid = 0
        self.foreign_frames = 0
        self.node_sequence_errors = 0
        self.sequence_faults = 0
        self.node_heartbeats = 0
        self.node_heartbeat_stale = 0
        self.node_heartbeat_lost = 0
        self.node_restarts = 0
        self.error_frames = 0
        self.error_bus_off = 0
        self.error_restarted = 0
        self.error_controller = 0
        self.error_passive = 0
        self.error_overflow = 0
        self.error_ack = 0
        self.error_protocol = 0
        self.error_other = 0
        self.tx_dropped = 0
        self.heartbeats_sent = 0
        self.estops_sent = 0
        self.clears_sent = 0

    def as_dict(self) -> dict[str, int]:
        """Every counter by name (a new dict: for status reports, not per tick)."""
        return {name: getattr(self, name) for name in self.__slots__}

    @property
    def sequence_errors(self) -> int:
        """Frames found out of sequence or foreign (gripperd's heartbeat's SeqErrors): stale,
        repeated, ahead, early or conflicting LVDT frames, frames on gripperd's own ids."""
        return (
            self.lvdt_stale
            + self.lvdt_repeated
            + self.lvdt_ahead
            + self.lvdt_early
            + self.lvdt_conflicts
            + self.foreign_frames
        )


class NodeStatus:
    """The node as gripperd last heard it: its heartbeat, and its LVDT frames' status.

    ``state`` is the state of the last accepted heartbeat, ``lvdt_state`` the worst
    state of the last tick's accepted LVDT frames (both ``NodeState`` values,
    ``STATE_UNKNOWN`` before the first; a FAULT in one frame of a tick is not hidden by
    the next); the node is ``faulted`` if either says FAULT or ESTOP, so the LVDT frames
    report a fault within a tick and neither source can hide what the other says. A
    heartbeat also brings ``fault``, ``counter`` and ``sequence_errors`` (the frames
    the node found out of sequence or foreign, modulo 256). ``last_heartbeat_s`` is
    on the backend's monotonic clock (``nan`` before the first heartbeat).
    """

    __slots__ = ("counter", "fault", "last_heartbeat_s", "lvdt_state", "sequence_errors", "state")

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.state = STATE_UNKNOWN
        self.lvdt_state = STATE_UNKNOWN
        self.fault = int(FaultCode.NONE)
        self.counter = 0
        self.sequence_errors = 0
        self.last_heartbeat_s = float("nan")

    @property
    def worst_state(self) -> int:
        """The worse of ``state`` and ``lvdt_state`` (ESTOP > FAULT > ACTIVE > ...)."""
        return max(self.state, self.lvdt_state)

    @property
    def faulted(self) -> bool:
        """Whether the node reports FAULT or ESTOP (its coils are off and latched)."""
        return self.worst_state >= NodeState.FAULT

    @property
    def state_name(self) -> str:
        """The name of ``worst_state``."""
        try:
            return NodeState(self.worst_state).name
        except ValueError:
            return "UNKNOWN"

    @property
    def fault_name(self) -> str:
        return fault_name(self.fault)
