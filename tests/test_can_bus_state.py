"""The CAN controller's error state from SocketCAN error frames and python-can."""

from __future__ import annotations

from typing import Any

import can
import pytest

from hal.can.bus_state import BusState, reported_state, state_after, worse
from hal.can.error_frames import (
    CAN_ERR_ACK,
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    CAN_ERR_CRTL_ACTIVE,
    CAN_ERR_CRTL_RX_OVERFLOW,
    CAN_ERR_CRTL_RX_WARNING,
    CAN_ERR_CRTL_TX_PASSIVE,
    CAN_ERR_RESTARTED,
)


def error_frame(error_class: int, detail: int = 0) -> can.Message:
    return can.Message(
        arbitration_id=error_class,
        is_error_frame=True,
        is_extended_id=False,
        data=bytes([0, detail, 0, 0, 0, 0, 0, 0]),
    )


@pytest.mark.parametrize(
    ("frame", "before", "after"),
    [
        (error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_WARNING), BusState.ERROR_ACTIVE, "warning"),
        (error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_TX_PASSIVE), BusState.ERROR_WARNING, "passive"),
        (error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE), BusState.ERROR_PASSIVE, "active"),
        (error_frame(CAN_ERR_BUSOFF), BusState.ERROR_PASSIVE, "bus_off"),
        (error_frame(CAN_ERR_RESTARTED), BusState.BUS_OFF, "active"),
        # no state in it: the state stays
        (error_frame(CAN_ERR_ACK), BusState.ERROR_PASSIVE, "passive"),
        (error_frame(CAN_ERR_CRTL, CAN_ERR_CRTL_RX_OVERFLOW), BusState.ERROR_WARNING, "warning"),
    ],
)
def test_error_frames_move_the_state(frame: can.Message, before: BusState, after: str) -> None:
    names = {"active": "error_active", "warning": "error_warning", "passive": "error_passive"}
    assert state_after(frame, before) == names.get(after, after)


class _KnowsItsState(can.BusABC):
    """A python-can bus whose interface reports its state (as pcan's does)."""

    def __init__(self, state: can.BusState) -> None:
        super().__init__(channel="test")
        self._state = state

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:  # noqa: ARG002
        return None, False

    @property
    def state(self) -> can.BusState:
        return self._state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        raise NotImplementedError


def test_python_can_reports_the_state_where_its_interface_knows_it() -> None:
    virtual: Any = can.Bus(interface="virtual", channel="test-bus-state")
    try:
        assert reported_state(virtual) is None  # BusABC's default says ACTIVE, knowing nothing
    finally:
        virtual.shutdown()
    bus = _KnowsItsState(can.BusState.PASSIVE)
    assert reported_state(bus) is BusState.ERROR_PASSIVE
    assert reported_state(_KnowsItsState(can.BusState.ERROR)) is BusState.BUS_OFF


def test_the_worse_state_wins() -> None:
    assert worse(BusState.ERROR_ACTIVE, BusState.ERROR_PASSIVE) is BusState.ERROR_PASSIVE
    assert worse(BusState.BUS_OFF, BusState.ERROR_ACTIVE) is BusState.BUS_OFF
    assert worse(BusState.ERROR_WARNING, None) is BusState.ERROR_WARNING
