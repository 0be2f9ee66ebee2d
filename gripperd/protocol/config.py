"""Where the control socket is and who may connect (section ``control_socket``).

Shared by the daemon, which serves the socket, and gripperctl, which finds it.  Permission
bits (``mode``) are written in octal, ``0660`` or ``0o660`` (``gripperd.config.modes``);
connecting to a Unix socket needs write permission, so ``0660`` with ``group`` set lets
exactly the owner and the members of ``group`` command the gripper (docs/daemon.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from gripperd.config.modes import socket_mode_problems
from hal.keys import param


@dataclass(frozen=True, slots=True)
class ControlSocketConfig:
    """The control socket (section ``control_socket``): path, permissions and limits.

    Under systemd, ``path`` belongs in the unit's ``RuntimeDirectory=`` (``/run/gripperd``
    for ``RuntimeDirectory=gripperd``), which systemd creates before the start and removes
    after the stop.  The directory must exist: the server does not create it.
    """

    enabled: bool = param(True, doc="Serve the control socket (false: no operator commands)")
    path: str = param(
        "/run/gripperd/control.sock",
        doc="Path of the control socket (AF_UNIX stream); its directory must exist",
    )
    mode: int = param(
        0o660,
        doc=(
            "Permission bits of the socket file, octal (0660 or 0o660); connecting needs "
            'write permission, so "other" gets no bits and the owner read and write'
        ),
        ge=0,
        le=0o777,
        octal=True,
    )
    group: str | None = param(
        "gripperd-operators",
        doc="Group given the socket file: the operators allowed to command (null: leave it)",
    )
    max_request_bytes: int = param(
        4096,
        doc="Longest request line; a longer one gets an error reply and the connection closed",
        unit="bytes",
        ge=64,
        le=65536,
    )
    max_clients: int = param(
        16,
        doc="Most clients connected at once; beyond them 8 extra connections serve only "
        "estop (each may buffer max_request_bytes and max_output_bytes)",
        ge=1,
        le=256,
    )
    max_output_bytes: int = param(
        65536,
        doc="Replies buffered for a client that does not read them; beyond it it is dropped",
        unit="bytes",
        ge=1024,
        le=1 << 20,
    )

    idle_timeout_s: float = param(
        60.0,
        doc="A client that sends no request for this long is disconnected (gripperctl "
        "reconnects); frees the table of clients that went away without closing",
        unit="s",
        ge=1,
        le=3600,
    )
    request_timeout_s: float = param(
        2.0,
        doc="A request line begun must end within this time, or the client is disconnected; "
        "also how long an extra connection (table full) has to send its estop",
        unit="s",
        ge=0.05,
        le=60,
    )
    max_requests_per_s: float = param(
        200.0,
        doc="Requests one client may send per second; more wait their turn (estop never waits)",
        unit="1/s",
        ge=1,
        le=10000,
    )

    def validate(self) -> list[tuple[str, str]]:
        problems = [("mode", message) for message in socket_mode_problems(self.mode)]
        if not self.enabled:
            return problems
        if not self.path:
            problems.append(("path", "must not be empty"))
        elif len(self.path.encode()) >= 108:
            problems.append(("path", "too long for a Unix socket (at most 107 bytes)"))
        if self.group is not None and not self.group:
            problems.append(("group", "must not be empty (null leaves the group alone)"))
        return problems
