"""gripperd's side of the wire: the open bus and the frames it sends, built once.

A frame the send buffer has no room for is dropped and counted, never waited for; any
other send error is ``bus_error``.  docs/can-protocol.md, *Error frames and full send
buffers*.
"""

from __future__ import annotations

import errno
import time
from typing import Final

import can

from hal.can.codec import encode_command, encode_estop, encode_heartbeat, encode_sync
from hal.can.counters import CanCounters
from hal.can.protocol import (
    ESTOP_GRIPPERD,
    HEARTBEAT_GRIPPERD,
    EStopAction,
    FrameSpec,
    LayoutSpec,
    NodeState,
)
from hal.errors import HalFault, HalFaultError
from hal.types import CoilCommand

#: errno values of a send that found no room: dropped, not fatal.
TX_FULL_ERRNOS: Final = frozenset({errno.ENOBUFS, errno.EAGAIN})
#: Pause between two attempts of ``resend_command`` [s].
_RETRY_S: Final = 0.001


def is_tx_full(exc: BaseException) -> bool:
    """Whether a send failed only because the transmit buffer is full."""
    if isinstance(exc, can.CanOperationError):
        if exc.error_code is None:  # python-can socketcan: socket not writable within 0 s
            return "buffer full" in str(exc).lower()
        return exc.error_code in TX_FULL_ERRNOS
    return isinstance(exc, OSError) and exc.errno in TX_FULL_ERRNOS


def bus_error(exc: BaseException, what: str) -> HalFaultError:
    """The fault for a bus that failed to ``what`` (send ..., receive)."""
    return HalFaultError(HalFault.BUS_ERROR, f"CAN bus failed to {what}: {exc}")


def make_message(spec: FrameSpec) -> can.Message:
    """A zero-filled message for ``spec``: 11-bit id, CAN FD with bit-rate switch if FD."""
    return can.Message(
        arbitration_id=spec.frame_id,
        is_extended_id=False,
        is_fd=spec.fd,
        bitrate_switch=spec.fd,
        data=bytes(spec.length),
        is_rx=False,
    )


class CanLink:
    """The bus and gripperd's outgoing frames: one ``can.Message`` each, built once.

    SYNC, COMMAND, HEARTBEAT_GRIPPERD and ESTOP_GRIPPERD are refilled in place from the
    precompiled codec, so a send allocates the payload ``bytes`` at most.  Reusing a
    message is safe: every python-can interface copies or packs it before ``send``
    returns (SocketCAN packs a ``struct can_frame``, ``virtual`` deep-copies it per
    receiver).  A send never blocks: a full buffer drops the frame and counts it
    (``tx_dropped``); only ``resend_command`` retries, for the coils-off of ``close``.
    """

    __slots__ = ("_command", "_estop", "_heartbeat", "_sync", "bus", "command_dropped", "counters")

    def __init__(self, bus: can.BusABC, layout: LayoutSpec, counters: CanCounters) -> None:
        self.bus = bus
        self.counters = counters
        self._sync = make_message(layout.sync)
        self._command = make_message(layout.command)
        self._heartbeat = make_message(HEARTBEAT_GRIPPERD)
        self._estop = make_message(ESTOP_GRIPPERD)
        #: Whether the last COMMAND was dropped (see ``resend_command``).
        self.command_dropped = False

    def send_sync(self, seq: int) -> bool:
        """Send SYNC(seq); False if the frame was dropped (buffer full)."""
        msg = self._sync
        msg.data[:] = encode_sync(seq)
        return self._send(msg)

    def send_command(self, seq: int, command: CoilCommand) -> bool:
        """Send COMMAND(seq, command); ``FrameError`` if the command cannot be encoded."""
        msg = self._command
        msg.data[:] = encode_command(seq, command)
        sent = self._send(msg)
        self.command_dropped = not sent
        return sent

    def resend_command(self, timeout_s: float) -> bool:
        """Send the last COMMAND again, retrying for up to ``timeout_s`` while the buffer
        is full: for the coils-off of ``close``, the last word, which must not be lost."""
        deadline = time.monotonic() + timeout_s
        while not self._send(self._command):
            if time.monotonic() >= deadline:
                return False
            time.sleep(_RETRY_S)
        self.command_dropped = False
        return True

    def send_heartbeat(
        self, state: NodeState, fault: int, counter: int, sequence_errors: int
    ) -> bool:
        msg = self._heartbeat
        msg.data[:] = encode_heartbeat(state, fault, counter, sequence_errors)
        return self._send(msg)

    def send_estop(self, action: EStopAction, fault: int, counter: int, challenge: int = 0) -> bool:
        msg = self._estop
        msg.data[:] = encode_estop(action, fault, counter, challenge)
        return self._send(msg)

    def sent_data(self, frame_id: int) -> bytearray | None:
        """The payload last sent on ``frame_id`` (None: not one of gripperd's frames), to
        tell an echo of our own frame (``receive_own_messages``) from another sender's."""
        for msg in (self._sync, self._command, self._heartbeat, self._estop):
            if msg.arbitration_id == frame_id:
                return msg.data
        return None

    def _send(self, msg: can.Message) -> bool:
        try:
            self.bus.send(msg)  # no timeout: never block the loop on a full queue
        except (can.CanOperationError, OSError) as exc:
            if not is_tx_full(exc):
                raise bus_error(exc, f"send frame {msg.arbitration_id:#05x}") from exc
            self.counters.tx_dropped += 1
            return False
        return True

    def shutdown(self) -> None:
        """Release the bus (python-can's ``shutdown`` is idempotent)."""
        self.bus.shutdown()
