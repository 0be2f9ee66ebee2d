"""Packing and unpacking of the protocol's payloads, and the sequence-counter rules.

The per-tick functions (``encode_sync``, ``encode_command``, ``decode_lvdt_finger``,
``decode_lvdt_all``) use precompiled ``struct.Struct`` objects and write into the
caller's ``Measurement``/``CoilCommand``: they allocate nothing but the payload ``bytes``
(``encode_sync`` not even that) and the small tuple ``struct`` returns.
``tests/test_can_protocol.py`` checks every layout against cantools on
``config/gripper.dbc``; ``python -m bench.bench_can_codec`` measures the cost.

Invalid input raises ``FrameError`` (a ``HalError`` and a ``ValueError``): a payload of
the wrong length, a coil index outside 0..3, a force fraction outside [0, 1], an unknown
state.
"""

from __future__ import annotations

import math
import struct
from enum import IntEnum
from typing import Final, NamedTuple

from hal.can.protocol import (
    COIL_BITS,
    FORCE_LEVEL_MAX,
    LVDT_INVALID,
    LVDT_MAX_COUNTS,
    SEQ_MODULUS,
    STATUS_LVDT_INVALID,
    STATUS_STATE_SHIFT,
    EStopAction,
    FaultCode,
    NodeState,
)
from hal.errors import HalError
from hal.types import CoilCommand, Measurement


class FrameError(HalError, ValueError):
    """A payload that does not fit its frame's layout, or a value the layout cannot carry."""


_SEQ_MASK: Final = SEQ_MODULUS - 1
_COIL_MASK: Final = (1 << COIL_BITS) - 1
_NAN: Final = math.nan

_COMMAND = struct.Struct("<5B")  # seq, coils (2 bits per finger), force level per finger
_LVDT_FINGER = struct.Struct("<3h2B")  # three readings [counts], seq, status
_LVDT_ALL = struct.Struct("<9h2B")  # nine readings (finger-major), seq, status
_HEARTBEAT = struct.Struct("<4B")  # state, fault, counter, sequence errors
_ESTOP = struct.Struct("<4B")  # action, fault, counter, challenge

# Bound methods, looked up once: the per-tick functions call them directly.
_pack_command = _COMMAND.pack
_unpack_command = _COMMAND.unpack
_pack_lvdt_finger = _LVDT_FINGER.pack
_unpack_lvdt_finger = _LVDT_FINGER.unpack
_pack_lvdt_all = _LVDT_ALL.pack
_unpack_lvdt_all = _LVDT_ALL.unpack

_SYNC_PAYLOADS: Final = tuple(bytes((i,)) for i in range(SEQ_MODULUS))
_VALID_STATES: Final = frozenset(s.value for s in NodeState)
_VALID_ACTIONS: Final = frozenset(a.value for a in EStopAction)
_FAULT_NAMES: Final = {f.value: f.name for f in FaultCode}


def _wrong_length(what: str, data: bytes, size: int) -> FrameError:
    return FrameError(f"{what} payload must be {size} bytes, got {len(data)}")


# -- SYNC ---------------------------------------------------------------------------------


def encode_sync(seq: int) -> bytes:
    """The SYNC payload for tick counter ``seq`` (taken modulo 256); no allocation."""
    return _SYNC_PAYLOADS[seq & _SEQ_MASK]


def decode_sync(data: bytes) -> int:
    """The tick counter of a SYNC payload."""
    if len(data) != 1:
        raise _wrong_length("SYNC", data, 1)
    return data[0]


# -- COMMAND ------------------------------------------------------------------------------


def encode_command(seq: int, command: CoilCommand) -> bytes:
    """The COMMAND payload: ``seq`` (the SYNC it answers), coil and force level per finger.

    ``command.force_fraction[f]`` in [0, 1] becomes the level ``floor(255 x + 0.5)``.
    """
    c0, c1, c2 = command.coil
    f0, f1, f2 = command.force_fraction
    if (c0 | c1 | c2) & ~_COIL_MASK or not (
        0.0 <= f0 <= 1.0 and 0.0 <= f1 <= 1.0 and 0.0 <= f2 <= 1.0
    ):
        raise FrameError(
            f"coil must be 0..3 and force_fraction in [0, 1], got coil {command.coil}, "
            f"force_fraction {command.force_fraction}"
        )
    return _pack_command(
        seq & _SEQ_MASK,
        c0 | c1 << 2 | c2 << 4,
        int(f0 * 255.0 + 0.5),
        int(f1 * 255.0 + 0.5),
        int(f2 * 255.0 + 0.5),
    )


def decode_command(data: bytes, out: CoilCommand) -> int:
    """Fill ``out`` from a COMMAND payload (the node's side); return its ``seq``."""
    try:
        seq, coils, l0, l1, l2 = _unpack_command(data)
    except struct.error:
        raise _wrong_length("COMMAND", data, _COMMAND.size) from None
    if coils >> 3 * COIL_BITS:
        raise FrameError(f"COMMAND reserved coil bits set: {coils:#04x}")
    coil, force = out.coil, out.force_fraction
    coil[0] = coils & _COIL_MASK
    coil[1] = coils >> 2 & _COIL_MASK
    coil[2] = coils >> 4 & _COIL_MASK
    force[0] = l0 / FORCE_LEVEL_MAX
    force[1] = l1 / FORCE_LEVEL_MAX
    force[2] = l2 / FORCE_LEVEL_MAX
    return int(seq)


# -- LVDT ---------------------------------------------------------------------------------


def lvdt_status(state: NodeState, invalid: bool = False) -> int:
    """The status byte of an LVDT frame: the node's state and the invalid-reading flag."""
    return int(state) << STATUS_STATE_SHIFT | (STATUS_LVDT_INVALID if invalid else 0)


def status_state(status: int) -> int:
    """The node's state (a ``NodeState`` value) carried in an LVDT frame's status byte."""
    return status >> STATUS_STATE_SHIFT


def status_invalid(status: int) -> bool:
    """Whether an LVDT frame's status byte flags an invalid reading."""
    return bool(status & STATUS_LVDT_INVALID)


def to_counts(x_m: float, counts_per_m: float) -> int:
    """An LVDT reading [m] as raw counts; ``LVDT_INVALID`` for NaN or out of range."""
    x = x_m * counts_per_m
    if not -LVDT_MAX_COUNTS - 0.5 < x < LVDT_MAX_COUNTS + 0.5:  # also catches NaN
        return LVDT_INVALID
    return math.floor(x + 0.5)


def encode_lvdt_finger(
    seq: int, state: NodeState, finger: int, lvdt_m: list[float], counts_per_m: float
) -> bytes:
    """LVDT_F<finger> payload (the node's side): ``lvdt_m[3 finger + i]`` [m], i = 0..2.

    A reading that is NaN or beyond +-32767 counts goes out as ``LVDT_INVALID`` and sets
    the status byte's invalid flag.
    """
    i = 3 * finger
    a = to_counts(lvdt_m[i], counts_per_m)
    b = to_counts(lvdt_m[i + 1], counts_per_m)
    c = to_counts(lvdt_m[i + 2], counts_per_m)
    invalid = LVDT_INVALID in (a, b, c)
    return _pack_lvdt_finger(a, b, c, seq & _SEQ_MASK, lvdt_status(state, invalid))


def encode_lvdt_all(seq: int, state: NodeState, lvdt_m: list[float], counts_per_m: float) -> bytes:
    """LVDT_FD payload (the node's side): the nine readings ``lvdt_m`` [m], finger-major."""
    counts = [to_counts(x, counts_per_m) for x in lvdt_m]
    invalid = LVDT_INVALID in counts
    return _pack_lvdt_all(*counts, seq & _SEQ_MASK, lvdt_status(state, invalid))


def decode_lvdt_finger(
    data: bytes, finger: int, out: Measurement, m_per_count: float
) -> tuple[int, int]:
    """Write finger ``finger``'s three readings [m] into ``out.lvdt_m``; return (seq, status).

    ``m_per_count`` is ``1 / finger.lvdt_counts_per_m``.  An invalid reading becomes NaN
    and the returned status has its invalid flag set (``status_invalid``), whatever the
    node put there; a frame whose flag is set carries no measurement: all three readings
    become NaN, whatever values it holds (so the supervisor latches measurement_invalid).
    """
    try:
        a, b, c, seq, status = _unpack_lvdt_finger(data)
    except struct.error:
        raise _wrong_length("LVDT", data, _LVDT_FINGER.size) from None
    lv = out.lvdt_m
    i = 3 * finger
    if status & STATUS_LVDT_INVALID or LVDT_INVALID in (a, b, c):
        lv[i] = lv[i + 1] = lv[i + 2] = _NAN
        return seq, status | STATUS_LVDT_INVALID
    lv[i] = a * m_per_count
    lv[i + 1] = b * m_per_count
    lv[i + 2] = c * m_per_count
    return seq, status


def decode_lvdt_all(data: bytes, out: Measurement, m_per_count: float) -> tuple[int, int]:
    """Write the nine readings [m] of an LVDT_FD payload into ``out.lvdt_m``; (seq, status).

    Invalid readings as in ``decode_lvdt_finger``: a sentinel reading is NaN, and a frame
    flagged invalid (by the node or for a sentinel) makes all nine NaN.
    """
    try:
        r = _unpack_lvdt_all(data)
    except struct.error:
        raise _wrong_length("LVDT_FD", data, _LVDT_ALL.size) from None
    lv = out.lvdt_m
    status = r[10]
    if status & STATUS_LVDT_INVALID or LVDT_INVALID in r:  # seq, status < 256: a reading
        for k in range(9):
            lv[k] = _NAN
        return r[9], status | STATUS_LVDT_INVALID
    lv[0] = r[0] * m_per_count
    lv[1] = r[1] * m_per_count
    lv[2] = r[2] * m_per_count
    lv[3] = r[3] * m_per_count
    lv[4] = r[4] * m_per_count
    lv[5] = r[5] * m_per_count
    lv[6] = r[6] * m_per_count
    lv[7] = r[7] * m_per_count
    lv[8] = r[8] * m_per_count
    return r[9], status


# -- HEARTBEAT and ESTOP (10 Hz and events: clarity over speed) ------------------------------


class Heartbeat(NamedTuple):
    """A decoded heartbeat: the sender's state, fault code, counter and sequence errors.

    ``fault`` is the raw code (a ``FaultCode`` value when known, see ``fault_name``), so a
    code from a newer node is still reported.  ``sequence_errors`` counts, modulo 256, the
    per-tick frames the sender found lost, stale or repeated.
    """

    state: NodeState
    fault: int
    counter: int
    sequence_errors: int


class EStop(NamedTuple):
    """A decoded ESTOP frame: STOP or CLEAR, the reason's fault code, a counter and, in
    gripperd's CLEAR, the node's challenge it echoes (0 otherwise)."""

    action: EStopAction
    fault: int
    counter: int
    challenge: int = 0


def fault_name(code: int) -> str:
    """``FaultCode`` name of ``code``, or ``UNKNOWN_<code>``."""
    return _FAULT_NAMES.get(code, f"UNKNOWN_{code}")


def encode_heartbeat(state: NodeState, fault: int, counter: int, sequence_errors: int = 0) -> bytes:
    """HEARTBEAT payload; ``counter`` and ``sequence_errors`` are taken modulo 256."""
    if not 0 <= fault <= 255:
        raise FrameError(f"fault code must be 0..255, got {fault}")
    return _HEARTBEAT.pack(int(state), fault, counter & _SEQ_MASK, sequence_errors & _SEQ_MASK)


def decode_heartbeat(data: bytes) -> Heartbeat:
    try:
        state, fault, counter, errors = _HEARTBEAT.unpack(data)
    except struct.error:
        raise _wrong_length("HEARTBEAT", data, _HEARTBEAT.size) from None
    if state not in _VALID_STATES:
        raise FrameError(f"HEARTBEAT with unknown node state {state}")
    return Heartbeat(NodeState(state), fault, counter, errors)


def encode_estop(action: EStopAction, fault: int, counter: int, challenge: int = 0) -> bytes:
    """ESTOP payload; ``counter`` and ``challenge`` are taken modulo 256."""
    if not 0 <= fault <= 255:
        raise FrameError(f"fault code must be 0..255, got {fault}")
    return _ESTOP.pack(int(action), fault, counter & _SEQ_MASK, challenge & _SEQ_MASK)


def decode_estop(data: bytes) -> EStop:
    """An ESTOP payload; ``FrameError`` if it cannot be decoded.  Both sides count such a
    frame and ignore it, as any malformed frame (docs/can-protocol.md, Emergency stop)."""
    try:
        action, fault, counter, challenge = _ESTOP.unpack(data)
    except struct.error:
        raise _wrong_length("ESTOP", data, _ESTOP.size) from None
    if action not in _VALID_ACTIONS:
        raise FrameError(f"ESTOP with unknown action {action}")
    return EStop(EStopAction(action), fault, counter, challenge)


# -- sequence counters ----------------------------------------------------------------------


class SeqStatus(IntEnum):
    """How a received counter relates to the last accepted one (docs/can-protocol.md)."""

    OK = 0  # the next one (or the first after reset): accepted
    LOST = 1  # ahead by 2..128: accepted, ``missed`` frames were lost in between
    STALE = 2  # behind by 1..127: an old frame, rejected
    REPEATED = 3  # equal: a duplicate, rejected (a stale run reaching it goes on as STALE)
    RESYNC = 4  # ``resync_after`` consecutive stale frames counting up: sender restarted


#: Largest forward step classified as LOST; anything further ahead counts as behind.
LOST_WINDOW: Final = SEQ_MODULUS // 2


def seq_age(expected: int, received: int) -> int:
    """How many ticks ``received`` lags ``expected`` (0: the expected one), modulo 256."""
    return (expected - received) & _SEQ_MASK


class SequenceTracker:
    """Classifies the counters of one stream (e.g. the node's heartbeats, the SYNCs).

    ``classify`` returns a ``SeqStatus``; after LOST, ``missed`` holds how many frames
    were lost.  OK, LOST and RESYNC frames are accepted (they move ``last``); STALE and
    REPEATED frames are not, and must not feed a watchdog: a sender whose counter froze
    is as dead as a silent one.  A sender that restarted counts up from an older value:
    after ``resync_after`` consecutive stale frames whose counters follow each other, the
    last is accepted as RESYNC.  Totals count every non-OK classification.
    """

    __slots__ = (
        "_run",
        "_run_last",
        "last",
        "lost_total",
        "missed",
        "repeated_total",
        "resync_after",
        "resync_total",
        "stale_total",
    )

    def __init__(self, resync_after: int = 3) -> None:
        if resync_after < 1:
            raise ValueError(f"resync_after must be >= 1, got {resync_after}")
        self.resync_after = resync_after
        self.last: int | None = None
        self.missed = 0
        self.lost_total = 0
        self.stale_total = 0
        self.repeated_total = 0
        self.resync_total = 0
        self._run = 0
        self._run_last = 0

    def reset(self) -> None:
        """Forget the reference: the next counter is accepted as OK (totals are kept)."""
        self.last = None
        self.missed = 0
        self._run = 0

    def classify(self, seq: int) -> SeqStatus:
        seq &= _SEQ_MASK
        last = self.last
        if last is None:
            self.last = seq
            self.missed = 0
            return SeqStatus.OK
        step = (seq - last) & _SEQ_MASK
        if step == 1:
            self.last = seq
            self.missed = 0
            self._run = 0
            return SeqStatus.OK
        if step == 0:
            if self._run and seq == (self._run_last + 1) & _SEQ_MASK:
                return self._stale(seq)  # the restarted sender's run reaches the old counter
            self.repeated_total += 1
            return SeqStatus.REPEATED
        if step <= LOST_WINDOW:
            self.last = seq
            self.missed = step - 1
            self.lost_total += step - 1
            self._run = 0
            return SeqStatus.LOST
        return self._stale(seq)

    def _stale(self, seq: int) -> SeqStatus:
        counting_up = self._run > 0 and seq == (self._run_last + 1) & _SEQ_MASK
        self._run = self._run + 1 if counting_up else 1
        self._run_last = seq
        if self._run >= self.resync_after:
            self.last = seq
            self.missed = 0
            self._run = 0
            self.resync_total += 1
            return SeqStatus.RESYNC
        self.stale_total += 1
        return SeqStatus.STALE


class EvidenceWindow:
    """Out-of-sequence or foreign frames: ``max_events`` within ``window`` trip it.

    Both sides feed it the frames that betray another sender (docs/can-protocol.md,
    Foreign senders), on a clock of their own ticks (SYNCs sent by gripperd, received by
    the node), so a loop that runs late or stalls counts the same as one on time:
    ``add(now, n)`` records ``n`` events at ``now`` and returns whether the window is
    tripped.  The last ``max_events`` event times sit in a ring, so an event allocates
    nothing.  ``active(now)``: tripped, and the last event less than ``window`` ago (the
    cause still holds); a whole window without events ends it.
    """

    __slots__ = ("_i", "_ring", "last", "max_events", "total", "tripped", "window")

    def __init__(self, max_events: int, window: float) -> None:
        if max_events < 1 or not window > 0:
            raise ValueError(f"max_events must be >= 1 and window > 0, got {max_events}, {window}")
        self.max_events = max_events
        self.window = window
        self._ring = [-math.inf] * max_events
        self._i = 0
        self.last = -math.inf
        self.total = 0
        self.tripped = False

    def reset(self) -> None:
        """Forget the events (the total is kept): after a reset edge."""
        ring = self._ring
        for k in range(len(ring)):
            ring[k] = -math.inf
        self.last = -math.inf
        self.tripped = False

    def add(self, now: float, n: int = 1) -> bool:
        """``n`` events at ``now``; True if ``max_events`` fell within ``window``."""
        if n <= 0:
            return self.tripped
        ring = self._ring
        size = len(ring)
        i = self._i
        for _ in range(min(n, size)):
            ring[i] = now
            i = (i + 1) % size
        self._i = i
        self.total += n
        self.last = now
        if now - ring[i] < self.window:  # ring[i]: the max_events-th most recent
            self.tripped = True
        return self.tripped

    def active(self, now: float) -> bool:
        """Whether the window is tripped and its cause still holds at ``now``."""
        if self.tripped and now - self.last >= self.window:
            self.tripped = False
        return self.tripped
