"""Configuration of the fixed-rate loop: how it waits for each deadline and what it keeps.

The rate itself is not here: it is ``control.rate_hz`` and reaches the loop as ``period_s``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from hal.keys import param

SleepStrategy = Literal["sleep", "sleep_spin"]
"""How the loop waits for a deadline: ``"sleep"`` sleeps to it; ``"sleep_spin"`` sleeps to
``spin_s`` before it, then busy-waits on the clock."""


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """How the fixed-rate loop waits for its absolute deadlines ``t0 + k * period``.

    The defaults come from ``python -m bench.bench_loop`` on the 2-core development VM
    without real-time privileges.  There, whenever the loop sleeps for a good part of the
    period the vCPU goes idle, and 1-2 % of wake-ups come back 0.15-5 ms late whatever the
    strategy, spin or timer slack: it is the hypervisor's latency in running an idle vCPU
    again (steal time), not the guest's scheduler (the loop's run-queue wait is < 1 %).
    The only setting that met the project's target (p99 lateness < 150 us at 2 kHz without
    real-time privileges) in every run is a pure busy-wait: ``spin_s`` >= the period, so
    the loop never sleeps (p99 4-19 us at 2 kHz, for ~100 % of one core).  The default
    ``spin_s`` is one 2 kHz period.  A busy-wait holds the GIL: the process's other Python
    threads get it only every ``sys.getswitchinterval()`` (5 ms).

    Where the platform wakes up promptly (bare metal, SCHED_FIFO on a quiet host), a
    ``spin_s`` of 100-200 us gives the same median (~1 us) for 10-40 % of a core.  Do not
    combine ``spin_s`` >= period with SCHED_FIFO: a FIFO thread that never sleeps starves
    the CPU's kernel threads and is throttled by ``sched_rt_runtime_us``.
    """

    sleep: Literal["sleep", "sleep_spin"] = param(
        "sleep_spin",
        doc="Wait strategy: sleep to the deadline, or sleep to spin_s before it then busy-wait",
    )
    spin_s: float = param(
        500e-6,
        doc="With sleep_spin: how long before the deadline to stop sleeping and busy-wait "
        "(a whole period or more: never sleep)",
        unit="s",
        ge=0,
        le=0.1,
    )
    stats_window: int = param(
        8192,
        doc="Number of most recent ticks kept for the lateness and compute-time percentiles "
        "(each status sorts a copy, holding the GIL: at most 65536)",
        unit="ticks",
        gt=0,
        le=65536,
    )
