"""The backends' fault codes (``hal.errors.HalFault``): one per cause, e-stops flagged.

Their values are the texts ``status`` and the logs have always carried (``bus_off``,
``node_leak``, ``node_estop_local``): the enum types them without changing the wire.
"""

from __future__ import annotations

import pytest

from hal.can.protocol import FaultCode
from hal.can.watch import NODE_FAULTS, RELAYED, node_fault_code
from hal.errors import HalFault, HalFaultError
from hal.sim.config import SimFault


def test_every_node_fault_code_has_its_own_relayed_code() -> None:
    for code in FaultCode:
        if code is FaultCode.NONE:
            continue
        relayed = node_fault_code(int(code))
        assert relayed.value == f"node_{code.name.lower()}"
        assert relayed in RELAYED
    assert len(set(NODE_FAULTS.values())) == len(FaultCode) - 1


def test_a_node_fault_code_this_version_does_not_know_is_a_node_fault() -> None:
    assert 200 not in set(FaultCode)
    assert node_fault_code(200) is HalFault.NODE_FAULT


def test_exactly_the_stops_are_estops() -> None:
    estops = {code for code in HalFault if code.is_estop}
    assert estops == {
        HalFault.ESTOP,
        HalFault.NODE_ESTOP,
        HalFault.NODE_ESTOP_LOCAL,
        HalFault.NODE_ESTOP_REMOTE,
    }


def test_the_error_text_is_the_codes_wire_text() -> None:
    err = HalFaultError(HalFault.BUS_OFF, "the CAN controller is bus-off")
    assert str(err) == "bus_off: the CAN controller is bus-off"
    assert err.code == "bus_off"  # a str enum: compares with the old texts


@pytest.mark.parametrize(("code", "problems"), [("node_leak", 0), ("node_lek", 1), ("", 1)])
def test_a_scheduled_hal_fault_takes_only_a_known_code(code: str, problems: int) -> None:
    assert len(SimFault(kind="hal_fault", code=code).validate()) == problems
