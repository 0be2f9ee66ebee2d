"""Configuration of the control socket: where it is, who may use it, and its limits.

``mode`` is the socket file's permission bits.  YAML has no ``0o`` literal: write it
either as the YAML 1.1 octal ``0660`` (PyYAML, which the loader uses, reads a leading
zero as octal: ``0660`` is 432) or as its decimal value ``432``.  ``0o660`` is *not* a
number in YAML 1.1 (it is read as text and refused).  Connecting to a Unix socket needs
write permission on it, so ``0660`` with ``group`` set lets exactly the file's owner and
the members of ``group`` command the gripper; everyone else gets ``EACCES``.
"""

from __future__ import annotations

from dataclasses import dataclass

from gripperd.config.fields import param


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
            "Permission bits of the socket file, as YAML 1.1 octal (0660) or decimal (432); "
            "connecting needs write permission"
        ),
        ge=0,
        le=0o7777,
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
    )
    max_clients: int = param(
        16,
        doc="Most clients connected at once; one more is told so and disconnected",
        gt=0,
    )
    max_output_bytes: int = param(
        65536,
        doc="Replies buffered for a client that does not read them; beyond it it is dropped",
        unit="bytes",
        ge=1024,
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
        problems: list[tuple[str, str]] = []
        if not self.enabled:
            return problems
        if not self.path:
            problems.append(("path", "must not be empty"))
        elif len(self.path.encode()) >= 108:
            problems.append(("path", "too long for a Unix socket (at most 107 bytes)"))
        if self.group is not None and not self.group:
            problems.append(("group", "must not be empty (null leaves the group alone)"))
        return problems
