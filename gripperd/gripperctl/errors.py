"""gripperctl's exit codes and the errors that carry them.

Every failure a person can cause or meet (a daemon that is not running, a socket they may
not use, a command the daemon refuses, a wait that times out) is one of these exceptions;
``gripperctl``'s ``main`` prints its message on stderr and exits with its code, never with a
traceback.
"""

from __future__ import annotations

from typing import Final

from gripperd.errors import GripperdError
from gripperd.protocol.replies import ErrorReply

EXIT_OK: Final = 0
"""The command was done (``jog --wait``: the finger settled)."""
EXIT_REFUSED: Final = 1
"""The daemon refused the command (its ``error`` sentence is printed), a recording failed,
or the state changed under a wait (a fault, a disable)."""
EXIT_USAGE: Final = 2
"""The command cannot run as given: bad arguments, an unreadable or invalid file, the
``plot`` extra (matplotlib) missing, interactive mode without a terminal."""
EXIT_UNREACHABLE: Final = 3
"""No daemon to talk to: no socket, nothing listening, no reply within ``--timeout``, or
the connection closed under us."""
EXIT_PERMISSION: Final = 4
"""Permission denied: on the control socket (join its group), or on a recording's file."""
EXIT_WAIT_TIMEOUT: Final = 5
"""A wait ran out of time: ``jog --wait`` (not settled) or ``record`` (file not written)."""
EXIT_PROTOCOL: Final = 6
"""The daemon's reply is not the protocol's: not one JSON object line with ``"ok"``, or a
field not as ``gripperd.protocol.replies`` declares it."""
EXIT_UNTRUSTED: Final = 7
"""The control socket is somewhere an impostor could have put it (a directory others can
write to, an owner that does not match), or another user listens on it: nothing was sent
(docs/gripperctl.md, *Trust before talking*)."""
EXIT_INTERRUPTED: Final = 130
"""Ctrl-C (SIGINT) outside the modes where it is the normal way out."""

EXIT_CODES_HELP: Final = """\
exit codes:
  0    done (jog --wait: the finger settled)
  1    refused by gripperd (its error is printed: fault, disabled, envelope, ...),
       a recording failed, or a fault/disable happened during a wait
  2    usage: bad arguments, unreadable or invalid file, matplotlib missing (plot)
  3    cannot reach gripperd: not running, no reply within --timeout, connection lost
  4    permission denied (control socket: join its group; recording file)
  5    wait timed out (jog --wait, record)
  6    protocol error: a reply that is not one JSON object line with "ok",
       or a field of it that is not the protocol's (the message names it)
  7    untrusted socket: in a directory others can write to, or owned or served
       by another user than its directory's owner; nothing was sent
  130  interrupted (Ctrl-C)"""


class CtlError(GripperdError):
    """A failure with a message for a person and the exit code that says what kind it is."""

    exit_code: int = EXIT_REFUSED


class UsageError(CtlError):
    """The command cannot run as given (arguments, files, missing optional packages)."""

    exit_code = EXIT_USAGE


class UnreachableError(CtlError):
    """No daemon answers on the socket (missing, refused, timed out, closed)."""

    exit_code = EXIT_UNREACHABLE


class DaemonNotRunningError(UnreachableError):
    """No socket file, or nothing listening on it."""


class NoReplyError(UnreachableError):
    """Connected, but no complete reply within the timeout."""


class ConnectionLostError(UnreachableError):
    """The daemon closed the connection before replying."""


class PermissionDeniedError(CtlError):
    """The operating system refused access (the socket's mode and group, a file's)."""

    exit_code = EXIT_PERMISSION


class UntrustedSocketError(CtlError):
    """The socket's place or its listener could be an impostor's: refused before talking."""

    exit_code = EXIT_UNTRUSTED


class ProtocolError(CtlError):
    """A reply that is not the protocol's."""

    exit_code = EXIT_PROTOCOL


class WaitTimeoutError(CtlError):
    """A wait for a condition (settled, recording written) ran out of time."""

    exit_code = EXIT_WAIT_TIMEOUT


class RefusedError(CtlError):
    """The daemon answered ``{"ok": false, "error": ...}``; ``reply`` is that answer."""

    exit_code = EXIT_REFUSED

    def __init__(self, cmd: str, reply: ErrorReply) -> None:
        self.cmd = cmd
        self.reply = reply
        self.error = reply.error or "no reason given"
        super().__init__(f"gripperd refused {cmd}: {self.error}")
