"""The terminal of the interactive mode: raw keys in, a redrawn status area out.

``RawTerminal`` puts stdin in raw mode with termios (no echo, no line editing, and no
signals from keys: Ctrl-C, Ctrl-Z and Ctrl-\\ arrive as keys, so the mode decides what
they do and always cleans up), keeps output processing (``\\n`` still starts a new line),
and restores the saved settings on exit, whatever the exit.  ``decode_keys`` turns the
bytes read into key names; it is pure, and keeps an incomplete escape sequence for the
next read.
"""

from __future__ import annotations

import contextlib
import os
import select
import termios
from types import TracebackType
from typing import Any, Final, Self, TextIO

ARROWS: Final = {b"A": "up", b"B": "down", b"C": "right", b"D": "left"}
CONTROL: Final = {
    b"\x03": "ctrl-c",
    b"\x04": "ctrl-d",
    b"\x1a": "ctrl-z",
    b"\x1c": "ctrl-\\",
    b" ": "space",
    b"\r": "enter",
    b"\n": "enter",
}
ESCAPE_WAIT_S: Final = 0.05
"""How long to wait for the rest of an escape sequence after a lone ESC, seconds."""


def decode_keys(data: bytes) -> tuple[list[str], bytes]:
    """Key names of ``data`` and the bytes of an unfinished escape sequence at its end.

    Arrows (``ESC [ A`` .. ``ESC [ D``, also ``ESC O A`` ..) are ``up``, ``down``, ``right``,
    ``left``; a few control keys have names (``ctrl-c``, ``space``, ...); any other
    printable byte is its character; other escape sequences are ``esc-seq`` and other
    control bytes are dropped.
    """
    keys: list[str] = []
    i = 0
    while i < len(data):
        b = data[i : i + 1]
        if b == b"\x1b":
            rest = data[i + 1 :]
            if not rest:
                return keys, data[i:]
            if rest[:1] in (b"[", b"O"):
                j = i + 2
                # CSI: parameter bytes 0x30-0x3f, intermediates 0x20-0x2f, final 0x40-0x7e
                while j < len(data) and 0x20 <= data[j] <= 0x3F:
                    j += 1
                if j >= len(data):
                    return keys, data[i:]
                final = data[j : j + 1]
                params = data[i + 2 : j]
                keys.append(ARROWS[final] if final in ARROWS and not params else "esc-seq")
                i = j + 1
                continue
            keys.append("esc")
            i += 1
            continue
        if b in CONTROL:
            keys.append(CONTROL[b])
        elif 0x21 <= data[i] <= 0x7E:
            keys.append(b.decode("ascii"))
        i += 1
    return keys, b""


class RawTerminal:
    """A context manager: ``fd`` in raw mode inside, restored (TCSADRAIN) on the way out."""

    def __init__(self, fd: int, out: TextIO) -> None:
        self.fd = fd
        self.out = out
        self._saved: list[Any] | None = None
        self._pending = b""

    def __enter__(self) -> Self:
        self._saved = termios.tcgetattr(self.fd)
        mode = termios.tcgetattr(self.fd)
        iflag, lflag, cc = 0, 3, 6
        mode[iflag] = int(mode[iflag]) & ~(
            termios.BRKINT | termios.ICRNL | termios.INPCK | termios.ISTRIP | termios.IXON
        )
        mode[lflag] = int(mode[lflag]) & ~(
            termios.ECHO | termios.ICANON | termios.IEXTEN | termios.ISIG
        )
        cc_list = mode[cc]
        assert isinstance(cc_list, list)
        cc_list[termios.VMIN] = 1
        cc_list[termios.VTIME] = 0
        termios.tcsetattr(self.fd, termios.TCSAFLUSH, mode)
        self.out.write("\x1b[?25l")  # hide the cursor while the status area is redrawn
        self.out.flush()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.restore()

    def restore(self) -> None:
        """Put the saved terminal settings back and show the cursor (idempotent)."""
        if self._saved is None:
            return
        with contextlib.suppress(termios.error, OSError):
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
        self._saved = None
        with contextlib.suppress(OSError, ValueError):
            self.out.write("\x1b[?25h\n")
            self.out.flush()

    def read_keys(self, timeout_s: float) -> list[str]:
        """Keys typed within ``timeout_s`` seconds (blocks in ``select``; [] on timeout).

        Raises ``EOFError`` when the terminal is gone (a hung-up ssh session).
        """
        ready, _, _ = select.select([self.fd], [], [], timeout_s)
        if not ready:
            return []
        data = self._pending + self._read()
        keys, self._pending = decode_keys(data)
        if self._pending:  # an escape sequence cut in two: its rest follows at once
            ready, _, _ = select.select([self.fd], [], [], ESCAPE_WAIT_S)
            more = self._read() if ready else b""
            keys2, self._pending = decode_keys(self._pending + more)
            keys += keys2
            if self._pending and not more:  # a lone ESC key
                keys += ["esc"] * self._pending.count(b"\x1b")
                self._pending = b""
        return keys

    def _read(self) -> bytes:
        data = os.read(self.fd, 1024)
        if not data:
            raise EOFError("the terminal closed")
        return data
