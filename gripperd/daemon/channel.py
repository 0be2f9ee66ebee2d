"""The two pipes between the control process and the loop: JSON objects, one per line.

The control process sends the requests the loop applies (``{"id", "deadline", "cmd",
...}``); the loop sends their replies (``{"id", "reply"}``) and its events
(``{"event": "recorded", ...}``).  Both ends are non-blocking: the loop never waits for
the control process.  A message the pipe has no room for stays in the end's own buffer
until ``flush``; past ``MAX_PENDING_BYTES`` (a peer that no longer reads) it is dropped
and counted, and the peer's timeouts answer for it.  End of file on the read side means
the peer has gone.  docs/daemon.md describes the messages.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
from typing import Any, Final

Message = dict[str, Any]

MAX_LINE_BYTES: Final = 1 << 20
"""A line longer than this is not one of ours: dropped, and counted as garbage."""
MAX_PENDING_BYTES: Final = 1 << 20
"""Output kept for a peer that does not read; beyond it messages are dropped."""
_READ_BYTES: Final = 65536


class ChannelEnd:
    """One process's end: it reads ``read_fd`` and writes ``write_fd`` (both non-blocking)."""

    __slots__ = ("_in", "_out", "closed", "dropped", "garbage", "inbox", "read_fd", "write_fd")

    def __init__(self, read_fd: int, write_fd: int) -> None:
        os.set_blocking(read_fd, False)
        os.set_blocking(write_fd, False)
        self.read_fd = read_fd
        self.write_fd = write_fd
        self._in = bytearray()
        self._out = bytearray()
        #: Messages read and not yet taken, oldest first.
        self.inbox: collections.deque[Message] = collections.deque()
        #: Whether the peer has closed its end (end of file, or a broken pipe).
        self.closed = False
        self.dropped = 0
        self.garbage = 0

    def send(self, message: Message) -> bool:
        """Queue ``message`` and write what the pipe takes; False if it was dropped."""
        if self.closed:
            return False
        try:
            data = json.dumps(message, separators=(",", ":"), allow_nan=False).encode()
        except (TypeError, ValueError):  # not JSON (a NaN, an object): dropped, counted
            self.garbage += 1
            return False
        data += b"\n"
        if len(self._out) + len(data) > MAX_PENDING_BYTES:
            self.dropped += 1
            return False
        self._out += data
        self.flush()
        return True

    @property
    def pending(self) -> bool:
        """Whether written messages wait for room in the pipe (``flush``)."""
        return bool(self._out)

    def flush(self) -> None:
        """Write what is pending, as far as the pipe takes it now."""
        out = self._out
        while out:
            try:
                n = os.write(self.write_fd, out)
            except BlockingIOError:
                return
            except OSError:  # EPIPE: the peer is gone
                self.closed = True
                out.clear()
                return
            del out[:n]

    def poll(self) -> bool:
        """Read what has arrived into ``inbox``; False once the peer has gone."""
        try:
            data = os.read(self.read_fd, _READ_BYTES)
        except BlockingIOError:
            return not self.closed
        except OSError:
            self.closed = True
            return False
        if not data:
            self.closed = True
            return False
        buf = self._in
        buf += data
        while True:
            nl = buf.find(b"\n")
            if nl < 0:
                if len(buf) > MAX_LINE_BYTES:
                    self.garbage += 1
                    buf.clear()
                return True
            line = bytes(buf[:nl])
            del buf[: nl + 1]
            try:
                message = json.loads(line)
            except ValueError:
                self.garbage += 1
                continue
            if isinstance(message, dict):
                self.inbox.append(message)
            else:
                self.garbage += 1

    def close(self) -> None:
        """Close both file descriptors (idempotent)."""
        for fd in (self.read_fd, self.write_fd):
            with contextlib.suppress(OSError):
                os.close(fd)
        self.read_fd = self.write_fd = -1
        self.closed = True


def channel_pair() -> tuple[ChannelEnd, ChannelEnd]:
    """``(loop end, control end)`` connected by two pipes (make it before the fork; each
    process then closes the other's end with ``close``)."""
    to_loop_r, to_loop_w = os.pipe()
    to_control_r, to_control_w = os.pipe()
    return ChannelEnd(to_loop_r, to_control_w), ChannelEnd(to_control_r, to_loop_w)
