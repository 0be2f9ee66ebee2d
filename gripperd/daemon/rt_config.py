"""Configuration of the process's real-time set-up: scheduler, CPUs, memory locking, gc.

Every setting is off or harmless by default, so that gripperd runs unchanged as a normal
user.  ``gripperd.daemon.realtime.apply_realtime`` applies them once, after the start-up
allocations and before the loop; a setting the system refuses is reported (one warning),
never fatal.
"""

from __future__ import annotations

from dataclasses import dataclass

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
