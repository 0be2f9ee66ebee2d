"""What every subcommand gets: where the socket is, the request timeout, the output."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import TextIO

from gripperd.gripperctl.client import ControlClient
from gripperd.gripperctl.paths import SocketPath, resolve_socket


@dataclass
class Context:
    """The global options of one ``gripperctl`` run.

    The socket path is resolved on first use, so that ``plot`` (which needs no daemon) does
    not read configuration files.  ``timeout_s`` bounds every connection and every reply.
    """

    socket_arg: str | None = None
    config_arg: str | None = None
    timeout_s: float = 5.0
    out: TextIO = field(default_factory=lambda: sys.stdout)
    err: TextIO = field(default_factory=lambda: sys.stderr)
    _socket: SocketPath | None = None

    @property
    def socket(self) -> SocketPath:
        if self._socket is None:
            self._socket = resolve_socket(self.socket_arg, self.config_arg)
        return self._socket

    def client(self) -> ControlClient:
        """A new (not yet connected) client of the resolved socket."""
        sock = self.socket
        return ControlClient(sock.path, self.timeout_s, sock.source)

    def print(self, text: str = "") -> None:
        print(text, file=self.out, flush=True)

    def warn(self, text: str) -> None:
        print(f"gripperctl: {text}", file=self.err, flush=True)
