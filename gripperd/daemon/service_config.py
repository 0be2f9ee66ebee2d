"""Configuration of the daemon's lifecycle (section ``daemon``) and recordings (``record``).

A recording is kept in memory until it is written: ``MAX_RECORD_BYTES`` bounds
``control.rate_hz x record.max_seconds x RECORD_BYTES_PER_TICK`` (a rule of the whole
configuration, in ``gripperd.config.schema``).
"""

from __future__ import annotations

from dataclasses import dataclass

from gripperd.config.modes import file_mode_problems
from gripperd.daemon.record_format import RECORD_BYTES_PER_TICK
from hal.keys import param

#: Largest recording buffer [bytes] (1 GiB: about 25 minutes at 2 kHz).
MAX_RECORD_BYTES = 1 << 30


@dataclass(frozen=True, slots=True)
class DaemonConfig:
    """The daemon's states and how it takes commands from the control socket."""

    start_enabled: bool = param(
        False,
        doc="Enable control at start-up (default: start disabled, coils off, until an "
        "operator's enable)",
    )
    settled_tolerance_deg: float = param(
        0.5,
        doc="A finger counts as settled once its reference has reached the target and the "
        "measured pose is within this angle of it",
        unit="deg",
        gt=0,
        le=10,
    )
    command_timeout_s: float = param(
        0.5,
        doc="A command the loop has not taken within this time gets a timeout reply and is "
        "never applied",
        unit="s",
        gt=0,
        le=5,
    )
    commands_per_tick: int = param(
        4, doc="Most control-socket commands the loop applies between two ticks", ge=1, le=64
    )
    reset_timeout_s: float = param(
        0.5,
        doc="How long a reset waits for its cause to go (on can: the node's answer to ESTOP "
        "CLEAR) before it is refused",
        unit="s",
        gt=0,
        le=10,
    )


@dataclass(frozen=True, slots=True)
class RecordConfig:
    """Recordings of per-tick data (the control socket's ``record`` command)."""

    directory: str = param(
        "/var/lib/gripperd/records",
        doc="Directory the CSV files are written to (relative: to gripperd's working "
        "directory); created if missing",
    )
    max_seconds: float = param(
        60.0,
        doc=f"Longest recording accepted; its memory, control.rate_hz x max_seconds x "
        f"{RECORD_BYTES_PER_TICK} bytes, must stay within {MAX_RECORD_BYTES >> 20} MiB "
        f"({MAX_RECORD_BYTES // (2000 * RECORD_BYTES_PER_TICK)} s at 2 kHz)",
        unit="s",
        gt=0,
        le=3600,
    )
    file_mode: int = param(
        0o640,
        doc="Permission bits of the recorded files, octal (0640 or 0o640), no bits for "
        '"other"; their group is control_socket.group, so operators can read them',
        ge=0,
        le=0o777,
        octal=True,
    )

    def validate(self) -> list[tuple[str, str]]:
        problems = [("file_mode", message) for message in file_mode_problems(self.file_mode)]
        if not self.directory:
            problems.append(("directory", "must not be empty"))
        return problems
