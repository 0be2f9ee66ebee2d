"""Apply the real-time set-up (``RealtimeConfig``) to this process, setting by setting.

``apply_realtime`` never raises for a refusal: its report says what was applied and what
the system refused, so gripperd starts as a normal user or in a container too.  Call it
from the loop's thread after the start-up allocations.  docs/daemon.md, *The real-time
set-up and systemd's watchdog*.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import resource
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

from gripperd.daemon.config import RealtimeConfig

# <sys/mman.h> on Linux x86, arm, riscv (alpha, powerpc and sparc use other values).
_MCL_CURRENT = 1
_MCL_FUTURE = 2

_SETTINGS = ("sched_fifo_priority", "cpu_affinity", "lock_memory", "gc_freeze")


class WarningLogger(Protocol):
    """What ``warn_refusals`` needs of a logger (a structlog logger has it)."""

    def warning(self, event: str, **kw: Any) -> Any: ...


@dataclass(slots=True)
class RealtimeReport:
    """What ``apply_realtime`` did: per configuration key, applied or refused and why.

    The ``_previous_*`` fields keep what was there before, for ``undo_realtime``.
    """

    applied: dict[str, str] = field(default_factory=dict)
    refused: dict[str, str] = field(default_factory=dict)
    _previous_scheduler: tuple[int, int] | None = None
    _previous_affinity: dict[int, set[int]] = field(default_factory=dict)
    _locked_memory: bool = False
    _froze_gc: bool = False

    @property
    def ok(self) -> bool:
        """True if nothing was refused."""
        return not self.refused

    def as_dict(self) -> dict[str, Any]:
        """For the status output and JSON: ``{"applied": {...}, "refused": {...}}``."""
        return {"applied": dict(self.applied), "refused": dict(self.refused)}


def apply_realtime(cfg: RealtimeConfig) -> RealtimeReport:
    """Apply every setting of ``cfg`` independently; a refusal is reported, never raised."""
    report = RealtimeReport()
    if cfg.sched_fifo_priority > 0:
        _apply_fifo(cfg.sched_fifo_priority, report)
    if cfg.cpu_affinity is not None:
        _apply_affinity(cfg.cpu_affinity, report)
    if cfg.lock_memory:
        _apply_mlockall(report)
    if cfg.gc_freeze:
        _apply_gc_freeze(report)
    return report


def warn_refusals(report: RealtimeReport, log: WarningLogger) -> bool:
    """Log ONE warning event listing every refusal of ``report``; False if there was none.

    The event is ``realtime_refused`` with ``refused`` (key -> reason), ``applied`` (what
    did take effect) and ``summary`` (every reason in one line, for a console).
    """
    if not report.refused:
        return False
    log.warning(
        "realtime_refused",
        summary="; ".join(report.refused[k] for k in _ordered(report.refused)),
        refused={k: report.refused[k] for k in _ordered(report.refused)},
        applied=sorted(report.applied),
    )
    return True


def undo_realtime(report: RealtimeReport) -> None:
    """Put back the scheduler, affinity, memory locking and gc state ``report`` changed."""
    if report._previous_scheduler is not None:
        policy, priority = report._previous_scheduler
        os.sched_setscheduler(0, policy, os.sched_param(priority))
        report._previous_scheduler = None
    for tid, cpus in report._previous_affinity.items():
        with contextlib.suppress(ProcessLookupError):  # the thread has ended since
            os.sched_setaffinity(tid, cpus)
    report._previous_affinity = {}
    if report._locked_memory:
        _libc().munlockall()
        report._locked_memory = False
    if report._froze_gc:
        gc.unfreeze()
        report._froze_gc = False


def _ordered(keys: Iterable[str]) -> list[str]:
    return sorted(keys, key=lambda k: _SETTINGS.index(k) if k in _SETTINGS else len(_SETTINGS))


def _apply_fifo(priority: int, report: RealtimeReport) -> None:
    key = "sched_fifo_priority"
    what = f"SCHED_FIFO priority {priority}"
    if not hasattr(os, "sched_setscheduler"):
        report.refused[key] = f"{what} refused: not supported on this platform"
        return
    previous = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        report.refused[key] = f"{what} refused: {_reason(exc)}{_fifo_hint(exc, priority)}"
        return
    report._previous_scheduler = previous
    report.applied[key] = f"{what} (loop thread {_tid()})"


def _fifo_hint(exc: OSError, priority: int) -> str:
    if exc.errno != 1:  # EPERM
        return ""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    limit = "unlimited" if soft == resource.RLIM_INFINITY else str(soft)
    return (
        f" (needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority}, systemd LimitRTPRIO=; "
        f"RLIMIT_RTPRIO is {limit})"
    )


def _apply_affinity(cpus: tuple[int, ...], report: RealtimeReport) -> None:
    key = "cpu_affinity"
    wanted = set(cpus)
    what = f"CPU affinity {_cpu_list(wanted)}"
    if not hasattr(os, "sched_setaffinity"):
        report.refused[key] = f"{what} refused: not supported on this platform"
        return
    count = os.cpu_count() or 0
    missing = {c for c in wanted if c >= count}
    if missing:
        report.refused[key] = (
            f"{what} refused: no CPU {_cpu_list(missing)} on this machine "
            f"(it has {count}: {_cpu_list(set(range(count)))})"
        )
        return
    tids = _thread_ids()
    previous: dict[int, set[int]] = {}
    for tid in tids:
        try:
            previous[tid] = os.sched_getaffinity(tid)
            os.sched_setaffinity(tid, wanted)
        except ProcessLookupError:
            previous.pop(tid, None)  # the thread ended meanwhile
        except OSError as exc:
            for done, old in previous.items():  # all threads or none
                if done != tid:
                    _quiet_setaffinity(done, old)
            allowed = _cpu_list(os.sched_getaffinity(0))
            report.refused[key] = (
                f"{what} refused: {_reason(exc)} (CPUs allowed to this process: {allowed})"
            )
            return
    report._previous_affinity = previous
    report.applied[key] = f"{what} ({len(previous)} thread(s))"


def _quiet_setaffinity(tid: int, cpus: set[int]) -> None:
    with contextlib.suppress(OSError):
        os.sched_setaffinity(tid, cpus)


def _thread_ids() -> list[int]:
    try:
        return sorted(int(name) for name in os.listdir("/proc/self/task"))
    except OSError:
        return [0]  # no /proc: the calling thread only


def _apply_mlockall(report: RealtimeReport) -> None:
    key = "lock_memory"
    what = "mlockall(MCL_CURRENT | MCL_FUTURE)"
    try:
        libc = _libc()
        mlockall = libc.mlockall
    except (OSError, AttributeError):
        report.refused[key] = f"{what} refused: no mlockall in this platform's C library"
        return
    if mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        report.refused[key] = f"{what} refused: {os.strerror(err)}{_mlock_hint(err)}"
        return
    report._locked_memory = True
    report.applied[key] = what


def _mlock_hint(err: int) -> str:
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    limit = "unlimited" if soft == resource.RLIM_INFINITY else f"{soft // 1024} KiB"
    if err == 12:  # ENOMEM: the process is bigger than RLIMIT_MEMLOCK
        return (
            f" (the process is larger than RLIMIT_MEMLOCK, {limit}; needs CAP_IPC_LOCK or "
            "systemd LimitMEMLOCK=infinity)"
        )
    if err == 1:  # EPERM
        return f" (needs CAP_IPC_LOCK or RLIMIT_MEMLOCK > 0; RLIMIT_MEMLOCK is {limit})"
    return ""


_LIBC: ctypes.CDLL | None = None


def _libc() -> ctypes.CDLL:
    global _LIBC  # noqa: PLW0603 - loaded once, on first use
    if _LIBC is None:
        _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return _LIBC


def _apply_gc_freeze(report: RealtimeReport) -> None:
    gc.collect()
    gc.freeze()
    report._froze_gc = True
    report.applied["gc_freeze"] = (
        f"gc.freeze(): {gc.get_freeze_count()} start-up objects out of the collector"
    )


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _tid() -> int:
    return int(getattr(os, "gettid", os.getpid)())


def _cpu_list(cpus: set[int]) -> str:
    """``{0, 1, 2, 5}`` -> ``"0-2,5"`` (the kernel's cpulist format)."""
    out: list[str] = []
    items = sorted(cpus)
    i = 0
    while i < len(items):
        j = i
        while j + 1 < len(items) and items[j + 1] == items[j] + 1:
            j += 1
        out.append(str(items[i]) if i == j else f"{items[i]}-{items[j]}")
        i = j + 1
    return ",".join(out) or "none"


__all__ = [
    "RealtimeConfig",
    "RealtimeReport",
    "WarningLogger",
    "apply_realtime",
    "undo_realtime",
    "warn_refusals",
]
