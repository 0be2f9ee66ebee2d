"""A small synchronous client of gripperd's control socket (docs/control-protocol.md).

Blocking sockets with a timeout, so a stuck daemon ends in ``NoReplyError``, never in a
hang; the socket is checked before anything is sent (``gripperd.gripperctl.trust``); replies
are the typed ones of ``gripperd.protocol.replies``.  docs/gripperctl.md.
"""

from __future__ import annotations

import contextlib
import errno
import grp
import json
import os
import pwd
import select
import socket
import stat
import time
from collections.abc import Mapping
from types import TracebackType
from typing import Any, Final, Self, TypeVar

from gripperd.gripperctl.errors import (
    ConnectionLostError,
    DaemonNotRunningError,
    NoReplyError,
    PermissionDeniedError,
    ProtocolError,
    RefusedError,
    UnreachableError,
    UsageError,
)
from gripperd.gripperctl.trust import check_peer, check_place
from gripperd.protocol.replies import (
    ErrorReply,
    JogReply,
    RecordReply,
    Reply,
    ReplyError,
    StateReply,
    StatusReply,
    parse_reply,
)

T = TypeVar("T")

DEFAULT_TIMEOUT_S: Final = 5.0
"""Longest wait for a connection or for one reply, in seconds."""
MAX_REPLY_BYTES: Final = 1 << 20
"""A reply line longer than this (1 MiB) is not the protocol's."""
_RECV_BYTES: Final = 65536
_BUSY_RETRY_S: Final = (0.005, 0.1)
"""First and longest pause between two connection attempts on a full listen queue [s]."""

START_HINT: Final = (
    "start it with `sudo systemctl start gripperd` (installed service) or "
    "`gripperd run --config FILE` (foreground)"
)


class ControlClient:
    """One connection to the control socket at ``path``; requests are answered in order.

    ``where`` says where the path came from (``--socket``, ``GRIPPERD_SOCKET``, a
    configuration file, the default) and is added to the not-running message, so that a
    wrong path is easy to spot.
    """

    def __init__(self, path: str, timeout_s: float = DEFAULT_TIMEOUT_S, where: str = "") -> None:
        self.path = path
        self.timeout_s = timeout_s
        self.where = where
        self._sock: socket.socket | None = None
        self._buf = b""

    # ------------------------------------------------------------------ connection

    def connect(self) -> Self:
        """Connect to a trusted socket, or raise the error that explains why not.

        A full listen queue (``EAGAIN``) is retried until ``timeout_s``, with pauses
        growing from 5 to 100 ms.
        """
        if self._sock is not None:
            return self
        checked = check_place(self.path)
        target = self.path
        if checked is not None and len(checked.real_path.encode()) < 108:
            target = checked.real_path  # the checked file, even if a link changes now
        deadline = time.monotonic() + self.timeout_s
        pause = _BUSY_RETRY_S[0]
        while True:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            sock.settimeout(max(0.001, deadline - time.monotonic()))
            try:
                sock.connect(target)
                break
            except BlockingIOError:  # EAGAIN: the listen queue is full, for now
                sock.close()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise self._busy() from None
                time.sleep(min(pause, left))
                pause = min(2 * pause, _BUSY_RETRY_S[1])
            except BaseException as exc:
                sock.close()
                raise self._connect_error(exc) from None
        if checked is not None:
            try:
                check_peer(sock, self.path, checked)
            except BaseException:
                sock.close()
                raise
        self._sock = sock
        self._buf = b""
        return self

    def _busy(self) -> NoReplyError:
        return NoReplyError(
            f"gripperd did not accept the connection on {self.path} within "
            f"{self.timeout_s:g} s: its listen queue stayed full (many clients connecting at "
            "once); try again, or a longer --timeout"
        )

    def _connect_error(self, exc: BaseException) -> BaseException:
        path, where = self.path, f" ({self.where})" if self.where else ""
        if isinstance(exc, (FileNotFoundError, NotADirectoryError)):
            return DaemonNotRunningError(
                f"gripperd is not running: there is no control socket at {path}{where}; "
                f"{START_HINT}"
            )
        if isinstance(exc, ConnectionRefusedError):
            return DaemonNotRunningError(
                f"gripperd is not running: nothing listens on {path}{where} "
                f"(a file left by a daemon that stopped); {START_HINT}"
            )
        if isinstance(exc, PermissionError):
            return PermissionDeniedError(permission_message(path))
        if isinstance(exc, TimeoutError):
            return NoReplyError(
                f"gripperd did not accept the connection on {path} within {self.timeout_s:g} s "
                "(it is overloaded or stuck; see `journalctl -u gripperd`)"
            )
        if isinstance(exc, OSError):
            if "too long" in str(exc):
                return UsageError(f"socket path too long for a Unix socket: {path}")
            return UnreachableError(f"cannot connect to gripperd at {path}{where}: {exc}")
        return exc

    def close(self) -> None:
        """Close the connection (idempotent)."""
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    @property
    def connected(self) -> bool:
        return self._sock is not None

    def __enter__(self) -> Self:
        return self.connect()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ requests

    def call(self, request: Mapping[str, Any]) -> Reply:
        """Send ``request`` and return the daemon's reply, ``ok`` true or false.

        Raises ``UnreachableError`` (no reply in time, connection lost) or
        ``ProtocolError`` (a reply that is not a JSON object with a boolean ``ok``).  After
        either the connection is closed: a late reply would otherwise answer the next
        request.
        """
        if self._sock is not None and _hung_up(self._sock):
            self.close()  # dropped while idle: nothing was outstanding, so connect again
        sock = self.connect()._sock
        assert sock is not None
        self._buf = b""
        deadline = time.monotonic() + self.timeout_s
        line = json.dumps(dict(request), allow_nan=False).encode() + b"\n"
        try:
            self._send(sock, line)
            raw = self._read_line(sock, deadline)
        except BaseException:
            self.close()
            raise
        return self._parse(raw)

    def _send(self, sock: socket.socket, line: bytes) -> None:
        sock.settimeout(self.timeout_s)
        try:
            sock.sendall(line)
        except TimeoutError:
            raise NoReplyError(
                f"gripperd did not take the request within {self.timeout_s:g} s on {self.path}"
            ) from None
        except OSError as exc:
            raise self._lost(exc) from None

    def command(self, cmd: str, **args: Any) -> Reply:
        """``call({"cmd": cmd, **args})``; an ``ok: false`` reply raises ``RefusedError``."""
        reply = self.call({"cmd": cmd, **args})
        if reply["ok"] is not True:
            raise RefusedError(cmd, typed(ErrorReply, cmd, reply))
        return reply

    def command_again(self, cmd: str, **args: Any) -> Reply:
        """``command``, sent once more on a new connection if the first was lost before
        its reply (the daemon restarted, or dropped this client just then).

        Only for requests that may be repeated without harm (``status``); a relative jog
        must not be.
        """
        try:
            return self.command(cmd, **args)
        except ConnectionLostError:
            self.close()
            return self.command(cmd, **args)

    # ------------------------------------------------------------------ typed commands

    def status(self) -> StatusReply:
        """``status`` (repeated once if its connection is lost: see ``command_again``)."""
        return typed(StatusReply, "status", self.command_again("status"))

    def change_state(self, cmd: str) -> StateReply:
        """``enable``, ``disable``, ``estop`` or ``reset``: the state after it."""
        return typed(StateReply, cmd, self.command(cmd))

    def jog(self, finger: int, **target: float) -> JogReply:
        """``jog`` with ``alpha_deg`` and ``phi_deg``, or ``dx_deg`` and ``dy_deg``."""
        return typed(JogReply, "jog", self.command("jog", finger=finger, **target))

    def record(self, seconds: float, name: str | None = None) -> RecordReply:
        """``record``: where the daemon writes the file (``name``: None for its default)."""
        args: dict[str, Any] = {"seconds": seconds}
        if name is not None:
            args["name"] = name
        return typed(RecordReply, "record", self.command("record", **args))

    def _read_line(self, sock: socket.socket, deadline: float) -> bytes:
        while True:
            end = self._buf.find(b"\n")
            if end >= 0:
                line, self._buf = self._buf[:end], self._buf[end + 1 :]
                if line.strip():
                    return line
                continue
            if len(self._buf) > MAX_REPLY_BYTES:
                raise ProtocolError(
                    f"gripperd's reply is longer than {MAX_REPLY_BYTES} bytes without a newline"
                )
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise self._no_reply()
            sock.settimeout(remaining)
            try:
                chunk = sock.recv(_RECV_BYTES)
            except TimeoutError:
                raise self._no_reply() from None
            except OSError as exc:
                raise self._lost(exc) from None
            if not chunk:
                raise self._lost(None)
            self._buf += chunk

    def _no_reply(self) -> NoReplyError:
        return NoReplyError(
            f"no reply from gripperd within {self.timeout_s:g} s on {self.path} "
            "(it is overloaded or stuck; a longer --timeout, or see `journalctl -u gripperd`)"
        )

    def _lost(self, exc: OSError | None) -> ConnectionLostError:
        why = f" ({exc.strerror or exc})" if exc is not None else ""
        partial = " in the middle of a reply" if self._buf else " before replying"
        return ConnectionLostError(
            f"gripperd closed the connection{partial}{why}: it stopped, or dropped this client"
        )

    @staticmethod
    def _parse(raw: bytes) -> Reply:
        shown = raw[:120].decode("utf-8", "replace")
        try:
            value = json.loads(raw)
        except (UnicodeDecodeError, ValueError):
            raise ProtocolError(f"gripperd's reply is not JSON: {shown!r}") from None
        if not isinstance(value, dict):
            raise ProtocolError(f"gripperd's reply is not a JSON object: {shown!r}")
        if not isinstance(value.get("ok"), bool):
            raise ProtocolError(f'gripperd\'s reply has no boolean "ok": {shown!r}')
        return value


def typed(cls: type[T], cmd: str, reply: Reply) -> T:
    """``reply`` (to ``cmd``) as ``cls``, or ``ProtocolError`` naming its bad field."""
    try:
        return parse_reply(cls, reply)
    except ReplyError as exc:
        raise ProtocolError(f"gripperd's reply to {cmd} is not the protocol's: {exc}") from None


def _hung_up(sock: socket.socket) -> bool:
    """Whether the daemon closed ``sock`` since the last reply (no request outstanding).

    Bytes waiting there answer no request of ours (a farewell line before an idle
    close, say) and are dropped.
    """
    while True:
        try:
            ready, _, _ = select.select([sock], [], [], 0)
            if not ready:
                return False
            chunk = sock.recv(_RECV_BYTES, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return False
        except (OSError, ValueError):
            return True
        if not chunk:
            return True


def permission_message(path: str) -> str:
    """Why connecting to ``path`` was refused, and how to get access (names the group)."""
    directory = os.path.dirname(path) or "."
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno not in (errno.EACCES, errno.EPERM):
            return f"permission denied on the control socket {path}"
        try:
            group = _group_name(os.stat(directory).st_gid)
        except OSError:
            return (
                f"permission denied: the directory of the control socket {path} cannot be "
                "searched by this user; ask the administrator for access"
            )
        return (
            f"permission denied: the directory {directory} of the control socket is closed "
            f"to this user (group {group}); join it with `sudo usermod -aG {group} $USER`, "
            "then log in again"
        )
    group = _group_name(st.st_gid)
    mode = stat.S_IMODE(st.st_mode)
    msg = (
        f"permission denied on the control socket {path} (group {group}, mode {mode:04o}): "
        f"only members of {group} may command the gripper; join it with "
        f"`sudo usermod -aG {group} $USER`, then log in again"
    )
    if _in_group_but_not_this_session(st.st_gid):
        msg += f" (you are in {group}, but this session started before: log in again)"
    if not mode & stat.S_IWGRP:
        msg += (
            f"; note that mode {mode:04o} does not let the group connect either: "
            "gripperd's control_socket.mode should be 0660"
        )
    return msg


def _group_name(gid: int) -> str:
    try:
        return grp.getgrgid(gid).gr_name
    except KeyError:
        return str(gid)


def _in_group_but_not_this_session(gid: int) -> bool:
    """The user is listed in the group's members, but the process does not have it."""
    try:
        user = pwd.getpwuid(os.getuid()).pw_name
        members = grp.getgrgid(gid).gr_mem
    except KeyError:
        return False
    return user in members and gid not in os.getgroups() and gid != os.getgid()
