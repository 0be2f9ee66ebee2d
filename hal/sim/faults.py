"""Scheduled sensor and link faults of the simulated gripper (``hal.sim.faults``).

A simulated gripper that fails on cue: for operator training, for checking a supervisor
configuration, and for the end-to-end tests of every fault cause.  Each fault is active
from ``start_s`` for ``duration_s`` of *simulated* time (ticks x period, so a run is as
deterministic as the rest of the simulation), then the cause is gone by itself, as a
loose connector that is pushed back in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hal.errors import HalFaultError
from hal.keys import param
from hal.types import COILS_PER_FINGER, N_FINGERS, Measurement


@dataclass(frozen=True, slots=True)
class SimFault:
    """One scheduled fault (an entry of ``hal.sim.faults``)."""

    kind: Literal["stale", "nan", "lvdt_offset", "hal_fault"] = param(
        "stale",
        doc="'stale': no measurement arrives (read timeouts); 'nan': the finger's first LVDT "
        "reads NaN; 'lvdt_offset': offset_m is added to the finger's three LVDTs; "
        "'hal_fault': every read raises the backend fault `code`",
    )
    finger: int = param(0, doc="The finger concerned (nan, lvdt_offset)", ge=0, le=N_FINGERS - 1)
    start_s: float = param(0.0, doc="Simulated time the fault starts", unit="s", ge=0, le=1e6)
    duration_s: float = param(1.0, doc="How long it lasts (simulated time)", unit="s", gt=0, le=1e6)
    offset_m: tuple[float, ...] = param(
        (0.0, 0.0, 0.0),
        doc="lvdt_offset: the offsets of the finger's three LVDTs",
        unit="m",
        ge=-0.1,
        le=0.1,
        length=3,
    )
    code: str = param(
        "bus_off",
        doc="hal_fault: the HalFaultError code (as the can backend's: bus_off, "
        "heartbeat_timeout, estop, node_leak, ...)",
    )

    def validate(self) -> list[tuple[str, str]]:
        if self.kind == "hal_fault" and not self.code:
            return [("code", "must not be empty")]
        return []


class FaultSchedule:
    """Applies the active faults to one tick's measurement; nothing to do when empty."""

    __slots__ = ("_faults",)

    def __init__(self, faults: tuple[SimFault, ...]) -> None:
        self._faults = faults

    def __bool__(self) -> bool:
        return bool(self._faults)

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
                    fault.code, f"simulated fault hal.sim.faults[{i}] at t = {t_s:.3f} s"
                )
        return fresh
