"""SocketCAN error frames: their classes, and what the ``can`` backend makes of them.

Every class is counted; only bus-off is a fault.  docs/can-protocol.md, *Error frames and
full send buffers*.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:
    import can

    from hal.can.counters import CanCounters

# Error classes: bits of the error frame's identifier (linux/can/error.h).
CAN_ERR_TX_TIMEOUT: Final = 0x001
CAN_ERR_LOSTARB: Final = 0x002
CAN_ERR_CRTL: Final = 0x004
CAN_ERR_PROT: Final = 0x008
CAN_ERR_TRX: Final = 0x010
CAN_ERR_ACK: Final = 0x020
CAN_ERR_BUSOFF: Final = 0x040
CAN_ERR_BUSERROR: Final = 0x080
CAN_ERR_RESTARTED: Final = 0x100
CAN_ERR_CNT: Final = 0x200

# Controller problems: bits of data[1] when CAN_ERR_CRTL is set.
CAN_ERR_CRTL_RX_OVERFLOW: Final = 0x01
CAN_ERR_CRTL_TX_OVERFLOW: Final = 0x02
CAN_ERR_CRTL_RX_WARNING: Final = 0x04
CAN_ERR_CRTL_TX_WARNING: Final = 0x08
CAN_ERR_CRTL_RX_PASSIVE: Final = 0x10
CAN_ERR_CRTL_TX_PASSIVE: Final = 0x20
CAN_ERR_CRTL_ACTIVE: Final = 0x40

_OVERFLOW: Final = CAN_ERR_CRTL_RX_OVERFLOW | CAN_ERR_CRTL_TX_OVERFLOW
_PASSIVE: Final = (
    CAN_ERR_CRTL_RX_WARNING
    | CAN_ERR_CRTL_TX_WARNING
    | CAN_ERR_CRTL_RX_PASSIVE
    | CAN_ERR_CRTL_TX_PASSIVE
)
_PROTOCOL: Final = CAN_ERR_PROT | CAN_ERR_BUSERROR
_OTHER: Final = CAN_ERR_LOSTARB | CAN_ERR_TRX | CAN_ERR_TX_TIMEOUT | CAN_ERR_CNT


def count_error_frame(msg: can.Message, counters: CanCounters) -> bool:
    """Count ``msg`` (an error frame) by class; return whether it reports bus-off."""
    cls = msg.arbitration_id
    counters.error_frames += 1
    if cls & CAN_ERR_CRTL:
        counters.error_controller += 1
        detail = msg.data[1] if len(msg.data) > 1 else 0
        if detail & _PASSIVE:
            counters.error_passive += 1
        if detail & _OVERFLOW:
            counters.error_overflow += 1
    if cls & CAN_ERR_ACK:
        counters.error_ack += 1
    if cls & _PROTOCOL:
        counters.error_protocol += 1
    if cls & _OTHER:
        counters.error_other += 1
    if cls & CAN_ERR_RESTARTED:
        counters.error_restarted += 1
    if cls & CAN_ERR_BUSOFF:
        counters.error_bus_off += 1
        return True
    return False
