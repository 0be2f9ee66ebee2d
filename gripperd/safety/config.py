"""The safety supervisor's limits (section ``supervisor``; docs/safety.md).

Every limit has bounds, so no value can switch a protection off; the rules that involve
the loop's rate or the finger (the overrun budget's window, the stall and jump bounds)
are checked by the root schema (``gripperd.schema``).
"""

from __future__ import annotations

from dataclasses import dataclass

from hal.keys import param


@dataclass(frozen=True, slots=True)
class SupervisorConfig:
    """Limits of the safety supervisor."""

    stale_ticks: int = param(
        3,
        doc="Consecutive ticks without a fresh measurement before a fault; with "
        "hal.read_timeout_s per tick at worst, at most 1 s in all",
        ge=1,
        le=1000,
    )
    lvdt_range_m: float = param(
        0.016,
        doc="Largest plausible LVDT displacement magnitude (the default spans 35 deg of tilt "
        "with the default finger, and the CAN frames' int16 range)",
        unit="m",
        gt=0,
        le=0.1,
    )
    consistency_m: float = param(
        0.002,
        doc="Largest plausible common-mode displacement of a finger's three LVDTs (the "
        "bellows' common mode is second order in the tilt)",
        unit="m",
        gt=0,
        le=0.01,
    )
    envelope_margin_deg: float = param(
        5.0,
        doc="A measured tilt beyond reference.max_alpha_deg plus this margin trips ENVELOPE "
        "(the sum is capped at 85 deg)",
        unit="deg",
        ge=0,
        le=45,
    )
    max_coil_on_s: float = param(
        0.5,
        doc="Longest time one coil may stay on without a break (voice coils heat up)",
        unit="s",
        gt=0,
        le=5,
    )
    max_overruns: int = param(
        50,
        doc="Missed deadlines (ticks that could not run on time, counted one per deadline: "
        "a 2 s freeze at 2 kHz misses 4000) within overrun_window_s that trip OVERRUN; at "
        "most the ticks in the window (a larger budget could never trip)",
        ge=1,
        le=100_000,
    )
    overrun_window_s: float = param(
        1.0,
        doc="Window of the overrun budget; the cause is gone after a whole window without one",
        unit="s",
        gt=0,
        le=60,
    )
    max_jump_deg: float = param(
        0.5,
        doc="A measured tilt that leaves the line through the two before it by more than "
        "this in one tick trips MEASUREMENT_JUMP: no coil accelerates a finger that fast, a "
        "sensor did (an LVDT offset, a bad frame)",
        unit="deg",
        gt=0,
        le=20,
    )
    common_mode_deg: float = param(
        0.5,
        doc="The three LVDTs' common mode against the geometry's, filtered over "
        "common_mode_time_s, as a tilt: beyond it MEASUREMENT_INCONSISTENT (an offset or gain "
        "error of one LVDT; about 0.2 mm of common-mode offset at the default finger)",
        unit="deg",
        gt=0,
        le=10,
    )
    common_mode_time_s: float = param(
        0.05,
        doc="Time constant of the common-mode filter (longer: smaller drifts, later)",
        unit="s",
        gt=0,
        le=5,
    )
    max_stall_s: float = param(
        0.1,
        doc="A tick that starts later than this after its deadline (the loop was frozen: "
        "SIGSTOP, a swap-in, a starved CPU) trips STALL before anything is written",
        unit="s",
        gt=0,
        le=1.0,
    )
