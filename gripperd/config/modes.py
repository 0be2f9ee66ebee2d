"""Permission bits of the files gripperd creates: what each kind of file may allow.

``control_socket.mode``: connecting to a Unix socket needs write permission on it, so any
bit for "other" users would let every local user command the gripper; the owner needs
read and write (a client run as gripperd's own user, root aside).  ``record.file_mode``:
recordings are for the operators' group, never for every local user.  Neither may set
the setuid, setgid or sticky bit (the loader refuses bits above 0777 and recognises the
decimal typo ``600``).  See docs in config/README.md.
"""

from __future__ import annotations

import stat

#: The owner's read and write bits.
OWNER_RW = 0o600
#: Every bit of "other" users.
OTHER_BITS = 0o007


def mode_text(mode: int) -> str:
    """``0660 (rw-rw----)``."""
    return f"0{mode:o} ({stat.filemode(stat.S_IFREG | mode)[1:]})"


def socket_mode_problems(mode: int) -> list[str]:
    """Why ``mode`` cannot be the control socket's, if it cannot."""
    problems = []
    if mode & OTHER_BITS:
        problems.append(
            f"{mode_text(mode)} lets every local user command the gripper (connecting needs "
            'only write permission): give "other" no bits, e.g. 0660 with '
            "control_socket.group, or 0600"
        )
    if mode & OWNER_RW != OWNER_RW:
        problems.append(
            f"{mode_text(mode)} does not give the owner read and write: e.g. 0660 or 0600"
        )
    return problems


def file_mode_problems(mode: int) -> list[str]:
    """Why ``mode`` cannot be a recording's, if it cannot."""
    if mode & OTHER_BITS:
        return [
            f'{mode_text(mode)} lets every local user at the recordings: give "other" no '
            "bits, e.g. 0640 (the operators read them through control_socket.group)"
        ]
    return []
