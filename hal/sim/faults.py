"""Scheduled sensor and link faults of the simulated gripper (``hal.sim.faults``).

A simulated gripper that fails on cue: for operator training, for checking a supervisor
configuration, and for the end-to-end tests of every fault cause.  Each fault is active
from ``start_s`` for ``duration_s`` of *simulated* time (ticks x period, so a run is as
deterministic as the rest of the simulation), then the cause is gone by itself, as a
loose connector that is pushed back in.
"""

from __future__ import annotations

import math

from hal.errors import HalFault, HalFaultError
from hal.sim.config import SimFault
from hal.types import COILS_PER_FINGER, Measurement


class FaultSchedule:
    """Applies the active faults to one tick's measurement; nothing to do when empty."""

    __slots__ = ("_codes", "_faults")

    def __init__(self, faults: tuple[SimFault, ...]) -> None:
        self._faults = faults
        self._codes = {i: HalFault(f.code) for i, f in enumerate(faults) if f.kind == "hal_fault"}

    def __bool__(self) -> bool:
        return bool(self._faults)

    def __len__(self) -> int:
        return len(self._faults)

    def active(self, t_s: float) -> list[str]:
        """What the faults active at ``t_s`` do, one text each (``faults[1] nan finger 2``)."""
        out = []
        for i, fault in enumerate(self._faults):
            if fault.start_s <= t_s < fault.start_s + fault.duration_s:
                what = f"faults[{i}] {fault.kind}"
                if fault.kind in ("nan", "lvdt_offset"):
                    what += f" finger {fault.finger}"
                elif fault.kind == "hal_fault":
                    what += f" {fault.code}"
                out.append(what)
        return out

    def apply(self, t_s: float, out: Measurement) -> bool:
        """Corrupt ``out`` as the faults active at ``t_s`` say; False: no measurement."""
        fresh = True
        for i, fault in enumerate(self._faults):
            if not fault.start_s <= t_s < fault.start_s + fault.duration_s:
                continue
            kind = fault.kind
            base = COILS_PER_FINGER * fault.finger
            if kind == "stale":
                fresh = False
            elif kind == "nan":
                out.lvdt_m[base] = math.nan
            elif kind == "lvdt_offset":
                for j in range(COILS_PER_FINGER):
                    out.lvdt_m[base + j] += fault.offset_m[j]
            else:
                raise HalFaultError(
                    self._codes[i], f"simulated fault hal.sim.faults[{i}] at t = {t_s:.3f} s"
                )
        return fresh
