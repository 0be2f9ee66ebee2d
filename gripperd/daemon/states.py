"""The daemon's state machine: its states, the events that move it, and the table.

Pure: no I/O, no clock, nothing of the daemon.  ``transition(state, event)`` is the next
state or a ``Refusal`` with the reason a command gets; ``gripperd.daemon.service`` takes
every transition through it, and the control process asks it which states take commands.
The README's and docs/control-protocol.md's diagrams are checked against ``TABLE``.

- ``starting`` until the backend is open and every finger's position is read; then
  ``disabled`` (coils off, estimators running), or ``enabled`` with
  ``daemon.start_enabled`` (``started_enabled``).
- ``fault`` when the supervisor latches a fault or an e-stop; only ``reset`` leaves it.
- ``shutdown`` once the loop has stopped (coils off); nothing leaves it.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from gripperd.protocol.replies import DaemonState

__all__ = [
    "COMMAND_STATES",
    "DRIVING_STATES",
    "STATES",
    "TABLE",
    "DaemonState",
    "Event",
    "Refusal",
    "no_commands",
    "transition",
]

#: The states in the order their index is published (``shared.STATE``).
STATES: Final = tuple(DaemonState)


class Event(StrEnum):
    """What happens to the daemon: a command from the socket, or the loop's own news."""

    STARTED = "started"  # the backend is open and every finger's position read
    STARTED_ENABLED = "started_enabled"  # the same, with daemon.start_enabled (or a scenario)
    ENABLE = "enable"
    DISABLE = "disable"
    JOG = "jog"
    RECORD = "record"
    RESET = "reset"  # the supervisor has cleared the fault (a reset it refuses moves nothing)
    FAULT = "fault"  # the supervisor latched a fault
    ESTOP = "estop"  # an e-stop: the socket, SIGUSR1, Ctrl-Z
    STOP = "stop"  # the loop has stopped, the backend is closed


@dataclass(frozen=True, slots=True)
class Refusal:
    """Why an event does not apply in a state; ``{fault}`` stands for the latched fault."""

    reason: str

    def text(self, fault: str = "") -> str:
        """The reason as a command's error reply says it."""
        return self.reason.format(fault=fault)


#: The states whose loop takes commands (the others refuse every one).
COMMAND_STATES: Final = frozenset({DaemonState.DISABLED, DaemonState.ENABLED, DaemonState.FAULT})
#: The states in which the controller drives the coils.
DRIVING_STATES: Final = frozenset({DaemonState.ENABLED})

_COMMANDS: Final = (Event.ENABLE, Event.DISABLE, Event.JOG, Event.RECORD, Event.RESET)


def _no_commands(state: DaemonState) -> dict[Event, DaemonState | Refusal]:
    refusal = Refusal(f"gripperd is {state}: no commands now")
    return dict.fromkeys(_COMMANDS, refusal)


def _table() -> dict[DaemonState, dict[Event, DaemonState | Refusal]]:
    S, E = DaemonState, Event
    started = Refusal("gripperd has started already")
    return {
        S.STARTING: {
            E.STARTED: S.DISABLED,
            E.STARTED_ENABLED: S.ENABLED,
            **_no_commands(S.STARTING),
            E.FAULT: S.FAULT,
            E.ESTOP: S.FAULT,
            E.STOP: S.SHUTDOWN,
        },
        S.DISABLED: {
            E.STARTED: started,
            E.STARTED_ENABLED: started,
            E.ENABLE: S.ENABLED,
            E.DISABLE: S.DISABLED,
            E.JOG: Refusal("gripper is disabled: enable it first"),
            E.RECORD: S.DISABLED,
            E.RESET: S.DISABLED,  # no fault: nothing done
            E.FAULT: S.FAULT,
            E.ESTOP: S.FAULT,
            E.STOP: S.SHUTDOWN,
        },
        S.ENABLED: {
            E.STARTED: started,
            E.STARTED_ENABLED: started,
            E.ENABLE: S.ENABLED,
            E.DISABLE: S.DISABLED,
            E.JOG: S.ENABLED,
            E.RECORD: S.ENABLED,
            E.RESET: S.ENABLED,
            E.FAULT: S.FAULT,
            E.ESTOP: S.FAULT,
            E.STOP: S.SHUTDOWN,
        },
        S.FAULT: {
            E.STARTED: S.FAULT,  # a fault latched while starting stays latched
            E.STARTED_ENABLED: S.FAULT,
            E.ENABLE: Refusal("in fault ({fault}): reset first"),
            E.DISABLE: S.FAULT,  # disable does not clear a fault
            E.JOG: Refusal("in fault ({fault}): reset, then enable"),
            E.RECORD: S.FAULT,
            E.RESET: S.DISABLED,
            E.FAULT: S.FAULT,
            E.ESTOP: S.FAULT,
            E.STOP: S.SHUTDOWN,
        },
        S.SHUTDOWN: {
            E.STARTED: started,
            E.STARTED_ENABLED: started,
            **_no_commands(S.SHUTDOWN),
            E.FAULT: S.SHUTDOWN,  # the coils are off for good
            E.ESTOP: S.SHUTDOWN,
            E.STOP: S.SHUTDOWN,
        },
    }


TABLE: Final = _table()
"""``TABLE[state][event]``: the next state (the same one: nothing changes), or a refusal."""


def transition(state: DaemonState, event: Event) -> DaemonState | Refusal:
    """The state ``event`` leads to from ``state``, or why it does not apply there."""
    return TABLE[state][event]


def no_commands(state: DaemonState) -> Refusal | None:
    """The refusal of every command in a state whose loop takes none, else None."""
    if state in COMMAND_STATES:
        return None
    outcome = TABLE[state][Event.ENABLE]
    assert isinstance(outcome, Refusal)
    return outcome
