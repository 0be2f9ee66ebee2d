"""The CAN controller's error state, as its error frames or python-can report it.

SocketCAN tells a state change in an error frame (``hal.can.error_frames``): bus-off,
restarted, and in a controller-problem frame the warning, passive or back-to-active
level.  ``state_after`` follows them; a new link starts error-active (the kernel says
nothing until the state changes).  Interfaces whose python-can bus knows its state
(``BusABC.state``: pcan, ixxat, ...) report it too (``reported_state``); the diagnostics
show the worse of the two (docs/control-protocol.md, ``diagnostics``).
"""

from __future__ import annotations

from enum import StrEnum
from typing import Final

import can

from hal.can.error_frames import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_ACTIVE,
    CAN_ERR_CRTL_RX_PASSIVE,
    CAN_ERR_CRTL_RX_WARNING,
    CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_CRTL_TX_WARNING,
    CAN_ERR_RESTARTED,
)


class BusState(StrEnum):
    """ISO 11898's fault confinement states (with SocketCAN's warning level), best first."""

    ERROR_ACTIVE = "error_active"
    ERROR_WARNING = "error_warning"  # an error counter reached 96
    ERROR_PASSIVE = "error_passive"  # an error counter reached 128
    BUS_OFF = "bus_off"  # the transmit error counter passed 255: off the bus


_RANK: Final = {state: i for i, state in enumerate(BusState)}
_PASSIVE: Final = CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE
_WARNING: Final = CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING
_FROM_PYTHON_CAN: Final = {
    can.BusState.ACTIVE: BusState.ERROR_ACTIVE,
    can.BusState.PASSIVE: BusState.ERROR_PASSIVE,
    can.BusState.ERROR: BusState.BUS_OFF,
}


def state_after(msg: can.Message, state: BusState) -> BusState:
    """The state once error frame ``msg`` has arrived (``state`` if it tells none)."""
    cls = msg.arbitration_id
    if cls & CAN_ERR_BUSOFF:
        return BusState.BUS_OFF
    if cls & CAN_ERR_RESTARTED:
        return BusState.ERROR_ACTIVE
    if cls & CAN_ERR_CRTL and len(msg.data) > 1:
        detail = msg.data[1]
        if detail & _PASSIVE:
            return BusState.ERROR_PASSIVE
        if detail & _WARNING:
            return BusState.ERROR_WARNING
        if detail & CAN_ERR_CRTL_ACTIVE:
            return BusState.ERROR_ACTIVE
    return state


def reported_state(bus: can.BusABC) -> BusState | None:
    """The state python-can's ``bus`` reports, None if its interface does not know it."""
    if type(bus).state is can.BusABC.state:  # the default: always ACTIVE, says nothing
        return None
    try:
        return _FROM_PYTHON_CAN.get(bus.state)
    except (can.CanError, OSError, NotImplementedError):
        return None


def worse(a: BusState, b: BusState | None) -> BusState:
    """The worse of two states (``a`` if ``b`` is None)."""
    return a if b is None or _RANK[a] >= _RANK[b] else b
