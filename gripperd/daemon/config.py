"""The daemon's sections: its states and commands (``daemon``), recordings (``record``)
and the real-time set-up (``realtime``); the control socket's is ``gripperd.protocol.config``.

``record.file_mode`` is octal (``gripperd.config.modes``).  Every real-time setting is off
or harmless by default and applies on its own; a setting the system refuses is one warning
(docs/daemon.md).
"""

from __future__ import annotations

from dataclasses import dataclass

from gripperd.calibration.store import CalibrationStore
from gripperd.config.modes import file_mode_problems
from gripperd.protocol.config import ControlSocketConfig
from gripperd.protocol.record_format import RECORD_BYTES_PER_TICK
from hal.keys import param


@dataclass(frozen=True, slots=True)
class RealtimeConfig:
    """The real-time set-up of the process (section ``realtime``).

    ``sched_fifo_priority`` is 0 (scheduler left alone) by default: a SCHED_FIFO thread
    that busy-waits starves the kernel threads of its CPU and is throttled by
    ``sched_rt_runtime_us`` (see ``loop``'s docstring on ``sleep_spin``), and the
    default loop (``loop.sleep: sleep_spin`` with ``spin_s`` of one period) never sleeps.
    For SCHED_FIFO use e.g. ``sched_fifo_priority: 80`` with ``loop.sleep: sleep`` (or a
    ``spin_s`` well below the period).  It needs CAP_SYS_NICE or an RLIMIT_RTPRIO (systemd
    ``LimitRTPRIO=``) at least as high.  Whether a CPU id exists is only known on the
    target, so ``cpu_affinity`` is checked when applied, not here.
    """

    sched_fifo_priority: int = param(
        0,
        doc=(
            "SCHED_FIFO priority of the loop thread, 1..99 (0: leave the scheduler alone; "
            "e.g. 80 with loop.sleep: sleep, never with a spin of a whole period)"
        ),
        ge=0,
        le=99,
    )
    cpu_affinity: tuple[int, ...] | None = param(
        None,
        doc="CPUs to pin every thread of the process to, e.g. [1] (null: all CPUs); ids up "
        "to 8191, Linux's largest NR_CPUS",
        ge=0,
        le=8191,
        max_length=1024,
    )
    lock_memory: bool = param(
        False,
        doc=(
            "mlockall(MCL_CURRENT | MCL_FUTURE): no page faults to swap in the loop "
            "(needs CAP_IPC_LOCK or a high enough LimitMEMLOCK)"
        ),
    )
    gc_freeze: bool = param(
        True,
        doc=(
            "gc.freeze() after start-up: the start-up objects leave the garbage collector, "
            "so its collections in the loop only scan what the loop allocated since"
        ),
    )

    def validate(self) -> list[tuple[str, str]]:
        if self.cpu_affinity is not None and not self.cpu_affinity:
            return [("cpu_affinity", "must list at least one CPU, or be null for all CPUs")]
        return []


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


@dataclass(frozen=True, slots=True)
class DaemonSetup:
    """What the daemon's two processes are told besides their components.

    ``gripperd.compose.daemon_setup`` builds it from the configuration, so the daemon
    never sees the root of the schema (docs/architecture.md).
    """

    rate_hz: float
    backend_name: str
    hot_path: str  # what runs the tick, as ``hal.hot_path.HotPath.describe`` says
    status_interval_s: float
    daemon: DaemonConfig
    record: RecordConfig
    control_socket: ControlSocketConfig
    calibration: CalibrationStore | None = None  # the calibration file (gripperd run)

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz
