"""The node's own safety: its state, its fault code and its two watchdogs.

Pure logic on an injected clock: no bus, no plant.  The command and host watchdogs and the
host's state drop the coils without latching; a STOP or a fault of the node's own latches
until CLEAR.  docs/can-protocol.md, *States, heartbeats, faults*.
"""

from __future__ import annotations

import math

from hal.can.protocol import FaultCode, NodeState

_LATCHED = frozenset({NodeState.FAULT, NodeState.ESTOP})


class NodeSafety:
    """The node's state machine (``NodeState``) and fault code (``FaultCode``)."""

    __slots__ = (
        "_command_deadline",
        "_host_deadline",
        "command_timeout_s",
        "fault",
        "host_faulted",
        "host_lost",
        "host_timeout_s",
        "state",
    )

    def __init__(self, command_timeout_s: float, host_timeout_s: float) -> None:
        if not (command_timeout_s > 0.0 and host_timeout_s > 0.0):
            raise ValueError(
                f"timeouts must be > 0 s, got command {command_timeout_s}, host {host_timeout_s}"
            )
        self.command_timeout_s = command_timeout_s
        self.host_timeout_s = host_timeout_s
        self.state = NodeState.BOOT
        self.fault = FaultCode.NONE
        self.host_lost = False
        self.host_faulted = False
        self._command_deadline = math.inf
        self._host_deadline = math.inf

    # -- queries -------------------------------------------------------------------------------
    @property
    def latched(self) -> bool:
        """Whether the node is in FAULT or ESTOP (only CLEAR leaves them)."""
        return self.state in _LATCHED

    @property
    def accepts_commands(self) -> bool:
        """Whether a valid COMMAND may drive the coils now."""
        return (
            self.state in (NodeState.IDLE, NodeState.ACTIVE)
            and not self.host_lost
            and not self.host_faulted
        )

    def next_deadline(self) -> float:
        """The earliest time [s] at which ``check`` can trip a watchdog (inf: none armed)."""
        if self.host_lost:
            return self._command_deadline
        return min(self._command_deadline, self._host_deadline)

    # -- events --------------------------------------------------------------------------------
    def start(self, now: float) -> None:
        """The link is up: IDLE, coils off, the host watchdog armed from ``now``."""
        self.state = NodeState.IDLE
        self.fault = FaultCode.NONE
        self.host_lost = False
        self.host_faulted = False
        self._command_deadline = math.inf
        self._host_deadline = now + self.host_timeout_s

    def command_applied(self, now: float) -> None:
        """A valid in-sequence COMMAND drove the coils: ACTIVE, command watchdog restarted."""
        self.state = NodeState.ACTIVE
        self.fault = FaultCode.NONE
        self._command_deadline = now + self.command_timeout_s

    def host_heartbeat(self, now: float) -> bool:
        """A fresh gripperd heartbeat; True if it ends a HEARTBEAT_TIMEOUT."""
        self._host_deadline = now + self.host_timeout_s
        if not self.host_lost:
            return False
        self.host_lost = False
        if self.fault == FaultCode.HEARTBEAT_TIMEOUT and not self.latched:
            self.fault = FaultCode.HOST_FAULT if self.host_faulted else FaultCode.NONE
        return True

    def host_state(self, faulted: bool) -> bool:
        """The host's heartbeat reports FAULT or ESTOP (``faulted``) or not; True when the
        coils must drop now (the host has just faulted)."""
        if faulted == self.host_faulted:
            return False
        self.host_faulted = faulted
        if faulted:
            self._command_deadline = math.inf
            if not self.latched:
                self.state = NodeState.IDLE
                self.fault = FaultCode.HOST_FAULT
            return True
        if self.fault == FaultCode.HOST_FAULT and not self.latched:
            self.fault = FaultCode.NONE
        return False

    def check(self, now: float) -> FaultCode | None:
        """Run the watchdogs; the fault that just tripped (coils must drop), else None."""
        if not self.host_lost and now >= self._host_deadline:
            self.host_lost = True
            self._command_deadline = math.inf
            if not self.latched:
                self.state = NodeState.IDLE
                self.fault = FaultCode.HEARTBEAT_TIMEOUT
            return FaultCode.HEARTBEAT_TIMEOUT
        if now >= self._command_deadline:
            self._command_deadline = math.inf
            if self.state == NodeState.ACTIVE:
                self.state = NodeState.IDLE
                self.fault = FaultCode.COMMAND_TIMEOUT
                return FaultCode.COMMAND_TIMEOUT
        return None

    def estop(self, reason: FaultCode) -> bool:
        """ESTOP_GRIPPERD STOP: latch ESTOP (a FAULT stays FAULT); True if newly stopped."""
        self._command_deadline = math.inf
        if self.latched:
            return False
        self.state = NodeState.ESTOP
        self.fault = reason
        return True

    def latch_fault(self, reason: FaultCode) -> bool:
        """A fault of the node's own: latch FAULT with ``reason``; True if newly faulted
        (an ESTOP becomes FAULT; a FAULT keeps its first reason)."""
        self._command_deadline = math.inf
        if self.state == NodeState.FAULT:
            return False
        self.state = NodeState.FAULT
        self.fault = reason
        return True

    def plant_fault(self, reason: FaultCode = FaultCode.INTERNAL) -> bool:
        """The plant (the electronics) failed: ``latch_fault(reason)``."""
        return self.latch_fault(reason)

    def clear(self) -> NodeState | None:
        """ESTOP_GRIPPERD CLEAR: leave FAULT or ESTOP for IDLE; the state left, else None."""
        if not self.latched:
            return None
        left = self.state
        self.state = NodeState.IDLE
        if self.host_lost:
            self.fault = FaultCode.HEARTBEAT_TIMEOUT
        elif self.host_faulted:
            self.fault = FaultCode.HOST_FAULT
        else:
            self.fault = FaultCode.NONE
        return left

    def stop(self) -> None:
        """The node shuts down: coils off, so ACTIVE becomes IDLE (latched states stay)."""
        self._command_deadline = math.inf
        if self.state == NodeState.ACTIVE:
            self.state = NodeState.IDLE
