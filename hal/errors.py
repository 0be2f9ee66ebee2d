"""The project's one error tree, rooted here in the lowest layer (the cantools pattern).

``GripperdError`` is the base of every error gripperd reports to a person without a
traceback; the HAL's own errors are its subclasses, and ``gripperd.errors`` adds the
configuration's.  ``HalFault`` is the code of a ``HalFaultError`` (docs/safety.md).
Exit statuses: README.md, "Exit status".
"""

from __future__ import annotations

from enum import StrEnum
from typing import Final


class GripperdError(Exception):
    """Base of every error gripperd reports to a user without a traceback; ``exit_code``
    is the status the command line ends with (2: usage; subclasses say otherwise)."""

    exit_code: int = 2


class HalError(GripperdError):
    """Base of the HAL's errors."""


class HalTimeoutError(HalError, TimeoutError):
    """No fresh measurement arrived within the read timeout."""


class HalFault(StrEnum):
    """What a backend reports as faulted: the code of a ``HalFaultError``.

    Its value is the code's text in messages, logs and ``status`` (``bus_off: ...``).
    ``NODE_<name>`` relays the node's ``hal.can.protocol.FaultCode`` ``<name>``;
    ``NODE_FAULT`` and ``NODE_ESTOP`` are the node's state before it has said why (or a
    code this version does not know).  ``is_estop``: an emergency stop, not a fault.
    """

    BUS_OFF = "bus_off"  # the CAN controller left the bus
    BUS_ERROR = "bus_error"  # the interface failed to send or receive
    BUS_OPEN = "bus_open"  # the interface could not be opened
    HEARTBEAT_TIMEOUT = "heartbeat_timeout"  # the node's heartbeat stopped
    SEQUENCE = "sequence"  # frames betray another sender on the bus
    LVDT_CONFLICT = "lvdt_conflict"  # two different LVDT frames for one finger and tick
    ESTOP = "estop"  # the node sent an e-stop
    NODE_IDLE = "node_idle"  # the node does not follow gripperd's commands
    NODE_FAULT = "node_fault"
    NODE_ESTOP = "node_estop"
    NODE_COMMAND_TIMEOUT = "node_command_timeout"
    NODE_HEARTBEAT_TIMEOUT = "node_heartbeat_timeout"
    NODE_LVDT_TIMEOUT = "node_lvdt_timeout"
    NODE_LVDT_INVALID = "node_lvdt_invalid"
    NODE_SEQUENCE = "node_sequence"
    NODE_BAD_FRAME = "node_bad_frame"
    NODE_COIL_OVERCURRENT = "node_coil_overcurrent"
    NODE_OVERTEMPERATURE = "node_overtemperature"
    NODE_UNDERVOLTAGE = "node_undervoltage"
    NODE_LEAK = "node_leak"
    NODE_BUS_ERROR = "node_bus_error"
    NODE_LOOP_OVERRUN = "node_loop_overrun"
    NODE_ESTOP_REMOTE = "node_estop_remote"
    NODE_ESTOP_LOCAL = "node_estop_local"
    NODE_ENVELOPE = "node_envelope"
    NODE_COIL_DUTY = "node_coil_duty"
    NODE_HOST_FAULT = "node_host_fault"
    NODE_LVDT_IMPLAUSIBLE = "node_lvdt_implausible"
    NODE_INTERNAL = "node_internal"
    SIM_DIVERGED = "sim_diverged"  # a simulated finger left the hemisphere

    @property
    def is_estop(self) -> bool:
        """Whether this is an emergency stop (the node's own, or relayed by it)."""
        return self in _ESTOPS


_ESTOPS: Final = frozenset(
    {HalFault.ESTOP, HalFault.NODE_ESTOP, HalFault.NODE_ESTOP_LOCAL, HalFault.NODE_ESTOP_REMOTE}
)


class HalFaultError(HalError):
    """The backend or the hardware behind it reports a fault (bus-off, node fault, ...)."""

    def __init__(self, code: HalFault, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
