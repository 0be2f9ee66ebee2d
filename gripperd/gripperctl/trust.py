"""Trust before talking: is the control socket where only gripperd could have put it?

Before anything is sent, the socket's directory, its owner, the directories above and the
listener's credentials are checked; a failure is ``UntrustedSocketError`` (exit 7).
docs/gripperctl.md, *Trust before talking*.
"""

from __future__ import annotations

import os
import pwd
import socket
import stat
import struct
from dataclasses import dataclass
from typing import Final

from gripperd.gripperctl.errors import UntrustedSocketError

_WRITABLE_BY_OTHERS: Final = stat.S_IWGRP | stat.S_IWOTH
FIX_HINT: Final = (
    "set control_socket.path to a socket in a private directory, one only gripperd's "
    "user can write to (the service: /run/gripperd/control.sock; config/sim.yaml: "
    "/tmp/gripperd-sim/control.sock, which gripperd creates with mode 0700)"
)


@dataclass(frozen=True, slots=True)
class Checked:
    """A socket whose place passed the checks: its real path and its owner's uid."""

    real_path: str
    owner_uid: int


def user_name(uid: int) -> str:
    """The user's name, or the number if it has none."""
    try:
        return pwd.getpwuid(uid).pw_name
    except KeyError:
        return str(uid)


def check_place(path: str, euid: int | None = None) -> Checked | None:
    """Checks 1-3 of the module docstring for the socket at ``path``.

    Returns what ``check_peer`` needs, None when there is nothing to check (no such file,
    not a socket, not allowed to look: ``connect`` says so), or raises
    ``UntrustedSocketError``.
    """
    me = os.geteuid() if euid is None else euid
    real = os.path.realpath(path)
    directory = os.path.dirname(real) or "/"
    try:
        st = os.lstat(real)
        st_dir = os.stat(directory)
    except OSError:
        return None
    if not stat.S_ISSOCK(st.st_mode):
        return None
    shown = path if real == path else f"{path} (really {real})"
    mode = stat.S_IMODE(st_dir.st_mode)
    if mode & _WRITABLE_BY_OTHERS:
        whom = "others" if mode & stat.S_IWOTH else "its group"
        sticky = ", sticky or not" if mode & stat.S_ISVTX else ""
        raise UntrustedSocketError(
            f"refusing to talk to {shown}: its directory {directory} is writable by {whom} "
            f"(mode {mode:04o}{sticky}), so another user could have put a socket there "
            f"before gripperd; {FIX_HINT}"
        )
    if st.st_uid not in (st_dir.st_uid, 0):
        raise UntrustedSocketError(
            f"refusing to talk to {shown}: the socket belongs to user {user_name(st.st_uid)}, "
            f"its directory {directory} to {user_name(st_dir.st_uid)}: not gripperd's own "
            f"socket; {FIX_HINT}"
        )
    if st_dir.st_uid not in (0, me):
        _check_ancestors(shown, directory, st_dir.st_uid)
    return Checked(real, st.st_uid)


def _check_ancestors(shown: str, directory: str, owner: int) -> None:
    above = directory
    while above != "/":
        above = os.path.dirname(above) or "/"
        try:
            st = os.stat(above)
        except OSError:
            return  # not ours to look at: connect will say what it finds
        mode = stat.S_IMODE(st.st_mode)
        if st.st_uid not in (0, owner) or mode & _WRITABLE_BY_OTHERS:
            why = (
                f"{above} above it is writable by others (mode {mode:04o})"
                if mode & _WRITABLE_BY_OTHERS
                else f"{above} above it belongs to {user_name(st.st_uid)}"
            )
            raise UntrustedSocketError(
                f"refusing to talk to {shown}: its directory {directory} belongs to "
                f"{user_name(owner)} (not root, not you), and {why}, so someone else could "
                f"have made that directory first; {FIX_HINT}"
            )


def peer_credentials(sock: socket.socket) -> tuple[int, int] | None:
    """``(pid, uid)`` of the process at the other end (None where the OS does not say)."""
    option = getattr(socket, "SO_PEERCRED", None)
    if option is None:  # pragma: no cover - Linux has it
        return None
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, option, struct.calcsize("3i"))
    except OSError:  # pragma: no cover - a connected AF_UNIX socket has credentials
        return None
    pid, uid, _gid = struct.unpack("3i", raw)
    return pid, uid


def check_peer(sock: socket.socket, shown: str, checked: Checked) -> None:
    """Check 4: the listener runs as the socket file's owner or as root."""
    creds = peer_credentials(sock)
    if creds is None:  # pragma: no cover - not on Linux
        return
    pid, uid = creds
    if uid in (checked.owner_uid, 0):
        return
    raise UntrustedSocketError(
        f"refusing to talk to {shown}: the process listening there (pid {pid}, user "
        f"{user_name(uid)}) is not the socket's owner ({user_name(checked.owner_uid)}): "
        f"another user is answering on gripperd's socket; nothing was sent.  Find it with "
        f"`ss -xlp | grep {checked.real_path}`, stop it and restart gripperd; {FIX_HINT}"
    )
