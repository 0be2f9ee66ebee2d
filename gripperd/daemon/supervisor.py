"""The safety supervisor's per-tick checks: coils off and a latched fault on any doubt.

Pure logic on plain floats, stepped once per tick by the daemon: ``check_measurement``,
``check_fingers`` and ``check_command`` look at what the loop read and is about to write,
``check_overrun`` at the loop's schedule; ``trip_hal``, ``estop`` and ``trip`` take faults
found elsewhere (the backend, an operator, the daemon).
The first fault latches with its code and message; ``reset`` clears it only when asked
and only once its cause is gone (the reset edge of LinuxCNC's ``estop_latch``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING

from gripperd.config.fields import param
from gripperd.control.finger import FingerController
from hal.base import COILS_PER_FINGER, N_FINGERS, CoilCommand, Measurement

if TYPE_CHECKING:
    from gripperd.config.schema import GripperdConfig


class Fault(StrEnum):
    """Why the supervisor dropped the coils."""

    MEASUREMENT_STALE = "measurement_stale"
    MEASUREMENT_INVALID = "measurement_invalid"  # NaN or infinite
    MEASUREMENT_RANGE = "measurement_range"
    MEASUREMENT_INCONSISTENT = "measurement_inconsistent"
    ENVELOPE = "envelope"
    COIL_DUTY = "coil_duty"
    OVERRUN = "overrun"  # the loop missed more deadlines than its budget
    ESTOP = "estop"  # an operator (control socket) or the node (CAN) stopped the gripper
    HAL = "hal"  # the backend reports a fault: bus-off, heartbeat loss, node fault, ...
    EXTERNAL = "external"  # tripped by the daemon for any other reason


def _is_estop(code: str) -> bool:
    """Whether a HAL fault code is an emergency stop (the node's own or relayed by it)."""
    return code == "estop" or code.startswith("node_estop")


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
        doc="Overruns (a deadline reached only after the next one passed) within "
        "overrun_window_s that trip OVERRUN; at most the ticks in the window (a larger "
        "budget could never trip)",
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


class Supervisor:
    """Latched fault state plus the per-tick checks; cost a few microseconds per tick.

    Causes are tracked apart from the latch: a measurement cause holds while readings are
    bad, an envelope cause while a finger is outside, a duty cause while the coil stays on,
    an overrun cause until a whole window passes without an overrun, a HAL cause until a
    read succeeds again (``hal_ok``), an e-stop until ``release_estop`` and any other
    external cause until ``cause_gone``.
    """

    @classmethod
    def from_config(cls, config: GripperdConfig) -> Supervisor:
        """The supervisor of ``config``: its envelope is the reference's plus the margin."""
        envelope_deg = config.reference.max_alpha_deg + config.supervisor.envelope_margin_deg
        envelope_rad = math.radians(min(envelope_deg, 85.0))
        return cls(config.supervisor, config.control.period_s, envelope_rad)

    def __init__(self, cfg: SupervisorConfig, period_s: float, max_alpha_rad: float) -> None:
        self.cfg = cfg
        self._dt = period_s
        self._max_on_ticks = max(1, math.ceil(cfg.max_coil_on_s / period_s))
        self._max_sin2 = math.sin(max_alpha_rad) ** 2
        self._max_alpha_deg = math.degrees(max_alpha_rad)
        self._stale = 0
        self._last_seq = -1
        self._on_coil = [0] * N_FINGERS
        self._on_ticks = [0] * N_FINGERS
        self._measurement_bad = False
        self._envelope_bad = False
        self._duty_bad = False
        self._overrun_bad = False
        self._hal_bad = False
        self._estop = False
        self._external = False
        # The slots of the last max_overruns overruns (-1: none yet), as a ring.
        self._overrun_ring = [-1] * cfg.max_overruns
        self._overrun_i = 0
        self._last_k = -1
        self._last_overrun_k = -1
        self._window_ticks = max(1, round(cfg.overrun_window_s / period_s))
        self.fault: Fault | None = None
        self.message = ""

    @property
    def faulted(self) -> bool:
        return self.fault is not None

    @property
    def cause_active(self) -> bool:
        """Whether any fault cause still holds (then ``reset`` refuses)."""
        return (
            self._measurement_bad
            or self._envelope_bad
            or self._duty_bad
            or self._overrun_bad
            or self._hal_bad
            or self._estop
            or self._external
        )

    def causes(self) -> list[str]:
        """The causes that still hold, by name (for an operator's refused reset)."""
        flags = (
            ("measurement", self._measurement_bad),
            ("envelope", self._envelope_bad),
            ("coil_duty", self._duty_bad),
            ("overrun", self._overrun_bad),
            ("hal", self._hal_bad),
            ("estop", self._estop),
            ("external", self._external),
        )
        return [name for name, held in flags if held]

    def _latch(self, fault: Fault, message: str) -> None:
        if self.fault is None:
            self.fault = fault
            self.message = message

    def trip(self, message: str) -> None:
        """An external fault found by the daemon: latch; the cause holds until ``cause_gone``."""
        self._external = True
        self._latch(Fault.EXTERNAL, message)

    def cause_gone(self) -> None:
        """The daemon reports that the cause of an external trip has cleared."""
        self._external = False

    def trip_hal(self, code: str, message: str) -> None:
        """The backend raised a fault (``HalFaultError``): ESTOP for an e-stop, else HAL.

        The cause holds until ``hal_ok``: backends raise for as long as the condition lasts.
        """
        self._hal_bad = True
        self._latch(Fault.ESTOP if _is_estop(code) else Fault.HAL, f"{code}: {message}")

    def hal_ok(self) -> None:
        """A read succeeded: whatever the backend raised before is over."""
        self._hal_bad = False

    def estop(self, message: str) -> None:
        """An operator's emergency stop: latch ESTOP; held until ``release_estop``."""
        self._estop = True
        self._latch(Fault.ESTOP, message)

    def release_estop(self) -> None:
        """The operator's reset is the release of their own e-stop."""
        self._estop = False

    def reset(self) -> bool:
        """Clear the latched fault if no cause holds any more; return whether it is clear."""
        if self.fault is None:
            return True
        if self.cause_active:
            return False
        self.fault = None
        self.message = ""
        return True

    # -- per tick ----------------------------------------------------------------------------
    def check_overrun(self, k: int) -> None:
        """Tick slot ``k`` is about to run: a jump of more than one slot was an overrun.

        ``max_overruns`` of them within ``overrun_window_s`` latch OVERRUN; the cause is
        gone once a whole window has passed since the last one.
        """
        last = self._last_k
        self._last_k = k
        if last < 0 or k - last <= 1:
            if self._overrun_bad and k - self._last_overrun_k > self._window_ticks:
                self._overrun_bad = False
            return
        ring = self._overrun_ring
        n = len(ring)
        i = self._overrun_i
        ring[i] = k
        i = (i + 1) % n
        self._overrun_i = i
        self._last_overrun_k = k
        oldest = ring[i]  # the first of the last n overruns, this one included
        if oldest >= 0 and k - oldest <= self._window_ticks:
            self._overrun_bad = True
            self._latch(
                Fault.OVERRUN,
                f"{len(ring)} overruns within {self.cfg.overrun_window_s:g} s "
                f"(the last skipped {k - last - 1} deadlines)",
            )

    def check_measurement(self, m: Measurement, fresh: bool) -> None:
        """Stale, NaN, out-of-range and inconsistent readings latch a fault."""
        if not fresh or m.seq == self._last_seq:
            self._stale += 1
            if self._stale >= self.cfg.stale_ticks:
                self._measurement_bad = True
                self._latch(
                    Fault.MEASUREMENT_STALE, f"no fresh measurement for {self._stale} ticks"
                )
            return
        self._stale = 0
        self._last_seq = m.seq
        problem = self._reading_problem(m.lvdt_m)
        self._measurement_bad = problem is not None
        if problem is not None:
            self._latch(*problem)

    def _reading_problem(self, z: list[float]) -> tuple[Fault, str] | None:
        rng = self.cfg.lvdt_range_m
        common = self.cfg.consistency_m
        for f in range(N_FINGERS):
            b = COILS_PER_FINGER * f
            z1, z2, z3 = z[b], z[b + 1], z[b + 2]
            if not (math.isfinite(z1) and math.isfinite(z2) and math.isfinite(z3)):
                return (Fault.MEASUREMENT_INVALID, f"finger {f}: an LVDT reading is not a number")
            if abs(z1) > rng or abs(z2) > rng or abs(z3) > rng:
                return (
                    Fault.MEASUREMENT_RANGE,
                    f"finger {f}: an LVDT reads beyond {rng * 1e3:g} mm",
                )
            if abs(z1 + z2 + z3) > common:
                return (
                    Fault.MEASUREMENT_INCONSISTENT,
                    f"finger {f}: the three LVDTs disagree (common mode "
                    f"{(z1 + z2 + z3) * 1e3:.2f} mm > {common * 1e3:g} mm)",
                )
        return None

    def check_envelope(self, tilts: Sequence[tuple[float, float]]) -> None:
        """A measured tilt beyond the envelope latches ENVELOPE (cause held while outside)."""
        bad = False
        for f, (p1, p2) in enumerate(tilts):
            if p1 * p1 + p2 * p2 > self._max_sin2:
                bad = True
                self._latch_envelope(f, p1, p2)
        self._envelope_bad = bad

    def check_fingers(self, fingers: Sequence[FingerController]) -> None:
        """``check_envelope`` on the controllers' measured tilts (no list built per tick)."""
        bad = False
        for f, fc in enumerate(fingers):
            p1, p2 = fc.p1, fc.p2
            if p1 * p1 + p2 * p2 > self._max_sin2:
                bad = True
                self._latch_envelope(f, p1, p2)
        self._envelope_bad = bad

    def _latch_envelope(self, finger: int, p1: float, p2: float) -> None:
        alpha = math.degrees(math.asin(min(1.0, math.hypot(p1, p2))))
        self._latch(
            Fault.ENVELOPE,
            f"finger {finger}: alpha {alpha:.1f} deg beyond the envelope "
            f"({self._max_alpha_deg:.1f} deg)",
        )

    def check_command(self, cmd: CoilCommand) -> None:
        """A coil on for longer than ``max_coil_on_s`` latches COIL_DUTY.

        While faulted ``apply`` switches every coil off, so the count restarts.
        """
        coil = cmd.coil
        bad = False
        if self.fault is not None:
            for f in range(N_FINGERS):
                self._on_coil[f] = 0
                self._on_ticks[f] = 0
            self._duty_bad = False
            return
        for f in range(N_FINGERS):
            c = coil[f]
            if c != 0 and c == self._on_coil[f]:
                self._on_ticks[f] += 1
                if self._on_ticks[f] >= self._max_on_ticks:
                    bad = True
                    self._latch(
                        Fault.COIL_DUTY,
                        f"finger {f}: coil {c} on for {self._on_ticks[f] * self._dt:.3f} s",
                    )
            else:
                self._on_coil[f] = c
                self._on_ticks[f] = 1 if c else 0
        self._duty_bad = bad

    def apply(self, cmd: CoilCommand) -> None:
        """While faulted, every coil is off (and the duty count restarts)."""
        if self.fault is not None:
            cmd.all_off()
