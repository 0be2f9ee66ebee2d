"""The CAN wire protocol between gripperd and the gripper's electronics (the node).

``config/gripper.dbc`` defines the protocol for CAN tools; this module is its single
source in Python: identifiers, payload lengths, which frames a tick exchanges in each
layout, and the enumerations carried on the wire.  ``tests/test_can_protocol.py`` checks
that the two agree.  ``docs/can-protocol.md`` explains the rules.

All payloads are little-endian (Intel byte order).  Identifiers are 11-bit; a lower
identifier wins arbitration, so the order of priority is e-stop, sync, command, LVDT
positions, heartbeats.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Final, Literal

from hal.types import COILS_PER_FINGER, N_FINGERS

Layout = Literal["classic", "fd"]
"""Frame layout of a tick: ``"classic"`` (8-byte frames) or ``"fd"`` (CAN FD with bit-rate
switching, all nine LVDT readings in one frame)."""

Sender = Literal["GRIPPERD", "NODE"]
"""Who transmits a frame: gripperd (the host) or the gripper's electronics (the node)."""

#: Modulus of every sequence counter on the wire (u8).
SEQ_MODULUS: Final = 256

#: Raw LVDT value that marks a reading as invalid (open or shorted coil, out of range).
LVDT_INVALID: Final = -32768
#: Largest magnitude of a valid raw LVDT reading [counts].
LVDT_MAX_COUNTS: Final = 32767

#: Raw force level that stands for the coil's rated force (force fraction 1).
FORCE_LEVEL_MAX: Final = 255

#: Bit of the LVDT frames' status byte: at least one reading of the frame is invalid.
STATUS_LVDT_INVALID: Final = 0x01
#: Shift of the node's state (``NodeState``, 4 bits) in the LVDT frames' status byte.
STATUS_STATE_SHIFT: Final = 4

#: Bits per coil index in the command frame's coil byte (finger f at bits 2f, 2f + 1).
COIL_BITS: Final = 2


class FrameId(IntEnum):
    """The 11-bit identifier of every frame (``config/gripper.dbc``)."""

    ESTOP_GRIPPERD = 0x001
    ESTOP_NODE = 0x002
    SYNC = 0x010
    SYNC_FD = 0x011
    COMMAND = 0x020
    COMMAND_FD = 0x021
    LVDT_F0 = 0x030
    LVDT_F1 = 0x031
    LVDT_F2 = 0x032
    LVDT_FD = 0x038
    HEARTBEAT_GRIPPERD = 0x700
    HEARTBEAT_NODE = 0x701


class NodeState(IntEnum):
    """State of gripperd or of the node, in heartbeats and in the LVDT frames' status.

    BOOT: starting, coils off.  IDLE: link up, readings valid, coils off.  ACTIVE: coils
    follow the commands.  FAULT and ESTOP: coils off and latched until gripperd sends an
    ESTOP frame with action CLEAR (and the cause is gone).
    """

    BOOT = 0
    IDLE = 1
    ACTIVE = 2
    FAULT = 3
    ESTOP = 4


class FaultCode(IntEnum):
    """Why a side is in FAULT or ESTOP (or sent an ESTOP frame); NONE when healthy."""

    NONE = 0
    COMMAND_TIMEOUT = 1
    HEARTBEAT_TIMEOUT = 2
    LVDT_TIMEOUT = 3
    LVDT_INVALID = 4
    SEQUENCE = 5
    BAD_FRAME = 6
    COIL_OVERCURRENT = 7
    OVERTEMPERATURE = 8
    UNDERVOLTAGE = 9
    LEAK = 10
    BUS_ERROR = 11
    LOOP_OVERRUN = 12
    ESTOP_REMOTE = 13
    ESTOP_LOCAL = 14
    ENVELOPE = 15
    COIL_DUTY = 16
    HOST_FAULT = 17
    LVDT_IMPLAUSIBLE = 18
    INTERNAL = 255


class EStopAction(IntEnum):
    """What an ESTOP frame asks: STOP latches the stop, CLEAR is the reset edge.

    A CLEAR counts only from gripperd, with ``Fault`` NONE and ``Challenge`` echoing the
    counter of one of the node's last two heartbeats (docs/can-protocol.md, Emergency stop).
    """

    CLEAR = 0
    STOP = 1


@dataclass(frozen=True, slots=True)
class FrameSpec:
    """One message of the DBC: its name, identifier, payload length [bytes] and format."""

    name: str
    frame_id: int
    length: int
    fd: bool
    sender: Sender


def _spec(frame_id: FrameId, length: int, sender: Sender, *, fd: bool = False) -> FrameSpec:
    return FrameSpec(frame_id.name, int(frame_id), length, fd, sender)


SYNC_LENGTH: Final = 1
COMMAND_LENGTH: Final = 5
LVDT_FINGER_LENGTH: Final = 2 * COILS_PER_FINGER + 2
LVDT_ALL_LENGTH: Final = 2 * N_FINGERS * COILS_PER_FINGER + 2
HEARTBEAT_LENGTH: Final = 4
ESTOP_LENGTH: Final = 4

ESTOP_GRIPPERD = _spec(FrameId.ESTOP_GRIPPERD, ESTOP_LENGTH, "GRIPPERD")
ESTOP_NODE = _spec(FrameId.ESTOP_NODE, ESTOP_LENGTH, "NODE")
SYNC = _spec(FrameId.SYNC, SYNC_LENGTH, "GRIPPERD")
SYNC_FD = _spec(FrameId.SYNC_FD, SYNC_LENGTH, "GRIPPERD", fd=True)
COMMAND = _spec(FrameId.COMMAND, COMMAND_LENGTH, "GRIPPERD")
COMMAND_FD = _spec(FrameId.COMMAND_FD, COMMAND_LENGTH, "GRIPPERD", fd=True)
LVDT_F0 = _spec(FrameId.LVDT_F0, LVDT_FINGER_LENGTH, "NODE")
LVDT_F1 = _spec(FrameId.LVDT_F1, LVDT_FINGER_LENGTH, "NODE")
LVDT_F2 = _spec(FrameId.LVDT_F2, LVDT_FINGER_LENGTH, "NODE")
LVDT_FD = _spec(FrameId.LVDT_FD, LVDT_ALL_LENGTH, "NODE", fd=True)
HEARTBEAT_GRIPPERD = _spec(FrameId.HEARTBEAT_GRIPPERD, HEARTBEAT_LENGTH, "GRIPPERD")
HEARTBEAT_NODE = _spec(FrameId.HEARTBEAT_NODE, HEARTBEAT_LENGTH, "NODE")

#: Every frame of the protocol, in identifier order.
FRAMES: Final = (
    ESTOP_GRIPPERD,
    ESTOP_NODE,
    SYNC,
    SYNC_FD,
    COMMAND,
    COMMAND_FD,
    LVDT_F0,
    LVDT_F1,
    LVDT_F2,
    LVDT_FD,
    HEARTBEAT_GRIPPERD,
    HEARTBEAT_NODE,
)

#: Frames sent once per heartbeat period whatever the layout (classic frames).
HEARTBEATS: Final = (HEARTBEAT_GRIPPERD, HEARTBEAT_NODE)


@dataclass(frozen=True, slots=True)
class LayoutSpec:
    """The frames one control tick exchanges: SYNC, the LVDT answer, one COMMAND.

    ``lvdt`` holds one frame per finger (classic) or a single frame with all nine
    readings (fd).  ``fd`` says whether the bus must be opened in CAN FD mode.
    """

    name: Layout
    fd: bool
    sync: FrameSpec
    lvdt: tuple[FrameSpec, ...]
    command: FrameSpec

    @property
    def per_tick(self) -> tuple[FrameSpec, ...]:
        """Every frame of one tick, in the order they are sent."""
        return (self.sync, *self.lvdt, self.command)

    @property
    def lvdt_ids(self) -> tuple[int, ...]:
        return tuple(f.frame_id for f in self.lvdt)


CLASSIC = LayoutSpec("classic", False, SYNC, (LVDT_F0, LVDT_F1, LVDT_F2), COMMAND)
FD = LayoutSpec("fd", True, SYNC_FD, (LVDT_FD,), COMMAND_FD)

#: The layouts by name (``hal.can.layout``).
LAYOUTS: Final[dict[str, LayoutSpec]] = {"classic": CLASSIC, "fd": FD}
