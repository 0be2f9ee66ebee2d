"""The safety supervisor's per-tick checks: coils off and a latched fault on any doubt.

Pure logic on plain floats, stepped once per tick by the daemon: ``check_measurement``,
``check_fingers`` and ``check_command`` look at what the loop read and is about to write,
``check_schedule`` at the loop's schedule; ``trip_hal``, ``estop`` and ``trip`` take faults
found elsewhere (the backend, an operator, the daemon).
The first fault latches with its code and message; ``reset`` clears it only when asked
and only once its cause is gone (the reset edge of LinuxCNC's ``estop_latch``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from enum import StrEnum
from typing import TYPE_CHECKING

from gripperd.control.finger import FingerController
from gripperd.display import alpha_deg
from gripperd.safety.config import SupervisorConfig
from hal.errors import HalFault
from hal.model.lvdt import ExactForward
from hal.model.params import FingerParams
from hal.types import COILS_PER_FINGER, N_FINGERS, CoilCommand, Measurement

if TYPE_CHECKING:
    pass


class Fault(StrEnum):
    """Why the supervisor dropped the coils."""

    MEASUREMENT_STALE = "measurement_stale"
    MEASUREMENT_INVALID = "measurement_invalid"  # NaN or infinite
    MEASUREMENT_RANGE = "measurement_range"
    MEASUREMENT_INCONSISTENT = "measurement_inconsistent"
    MEASUREMENT_JUMP = "measurement_jump"  # a tilt step no coil can make: a sensor did
    ENVELOPE = "envelope"
    COIL_DUTY = "coil_duty"
    OVERRUN = "overrun"  # the loop missed more deadlines than its budget
    STALL = "stall"  # one tick started more than max_stall_s late: the loop was frozen
    ESTOP = "estop"  # an operator (control socket) or the node (CAN) stopped the gripper
    HAL = "hal"  # the backend reports a fault: bus-off, heartbeat loss, node fault, ...
    EXTERNAL = "external"  # tripped by the daemon for any other reason


#: The causes a fault can hold by, in the order of ``Supervisor.cause_bits``.
CAUSE_NAMES: tuple[str, ...] = (
    "measurement",
    "envelope",
    "coil_duty",
    "schedule",
    "hal",
    "estop",
    "external",
)


class Supervisor:
    """Latched fault state plus the per-tick checks; cost a few microseconds per tick.

    Causes are tracked apart from the latch: a measurement cause holds while readings are
    bad, an envelope cause while a finger is outside, a duty cause while the coil stays on,
    an overrun cause until a whole window passes without an overrun, a HAL cause until a
    read succeeds again (``hal_ok``), an e-stop until ``release_estop`` and any other
    external cause until ``cause_gone``.
    """

    def __init__(
        self,
        cfg: SupervisorConfig,
        period_s: float,
        max_alpha_rad: float,
        finger: FingerParams | None = None,
    ) -> None:
        """``finger``: the geometry the LVDTs' common mode is checked against."""
        self.cfg = cfg
        self._dt = period_s
        geometry = FingerParams() if finger is None else finger
        self._d = geometry.lever_arm_m
        self._forward = ExactForward(geometry.lever_arm_m, geometry.joint_offset_m)
        self._area = geometry.area_ratio
        # The common mode's residual as a tilt [rad]: sum(z) / area - sum(z(p)), / (3 d).
        self._cm_per_m = 1.0 / (3.0 * geometry.lever_arm_m)
        self._max_jump2 = math.radians(cfg.max_jump_deg) ** 2
        self._cm_limit = math.radians(cfg.common_mode_deg)
        self._cm_alpha = min(1.0, period_s / cfg.common_mode_time_s)
        self._cm = [0.0] * N_FINGERS
        # The measured tilts of the two ticks before (NaN: none usable yet).
        self._prev = [math.nan] * (2 * N_FINGERS)
        self._prev2 = [math.nan] * (2 * N_FINGERS)
        self._consecutive = False
        self._sensor_bad = False
        self._max_on_ticks = max(1, math.ceil(cfg.max_coil_on_s / period_s))
        self._max_stall_s = cfg.max_stall_s
        self._max_sin2 = math.sin(max_alpha_rad) ** 2
        self._max_alpha_deg = math.degrees(max_alpha_rad)
        self._stale = 0
        self._last_seq = -1
        self._on_coil = [0] * N_FINGERS
        self._on_ticks = [0] * N_FINGERS
        self._measurement_bad = False
        self._envelope_bad = False
        self._duty_bad = False
        self._schedule_bad = False
        self._hal_bad = False
        self._hal_estop = False
        self._estop = False
        self._external = False
        # The slots of the last max_overruns overruns (-1: none yet), as a ring.
        self._budget = cfg.max_overruns
        self._event_slots = [0] * cfg.max_overruns
        self._event_counts = [0] * cfg.max_overruns
        self._event_head = self._event_size = self._event_total = 0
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
            or self._sensor_bad
            or self._envelope_bad
            or self._duty_bad
            or self._schedule_bad
            or self._hal_bad
            or self._estop
            or self._external
        )

    @property
    def reset_blocked(self) -> bool:
        """Whether a reset would be refused now: a cause holds that the reset itself does
        not release (it releases the operator's e-stop, and asks the node to release its
        own with ESTOP CLEAR)."""
        return (
            self._measurement_bad
            or self._sensor_bad
            or self._envelope_bad
            or self._duty_bad
            or self._schedule_bad
            or (self._hal_bad and not self._hal_estop)
            or self._external
        )

    def _flags(self) -> tuple[bool, ...]:
        return (
            self._measurement_bad or self._sensor_bad,
            self._envelope_bad,
            self._duty_bad,
            self._schedule_bad,
            self._hal_bad,
            self._estop,
            self._external,
        )

    def causes(self) -> list[str]:
        """The causes that still hold, by name (for an operator's refused reset)."""
        return [name for name, held in zip(CAUSE_NAMES, self._flags(), strict=True) if held]

    @property
    def cause_bits(self) -> int:
        """The causes that still hold as a bit mask (bit i: ``CAUSE_NAMES[i]``)."""
        bits = 0
        for i, held in enumerate(self._flags()):
            if held:
                bits |= 1 << i
        return bits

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

    def trip_hal(self, code: HalFault, message: str) -> None:
        """The backend raised a fault (``HalFaultError``): ESTOP for an e-stop, else HAL.

        The cause holds until ``hal_ok``: backends raise for as long as the condition lasts.
        """
        self._hal_bad = True
        self._hal_estop = code.is_estop
        self._latch(Fault.ESTOP if self._hal_estop else Fault.HAL, f"{code}: {message}")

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
    def check_schedule(self, k: int, lateness_s: float) -> None:
        """Tick slot ``k`` is about to run, ``lateness_s`` after the first deadline it missed.

        A lateness beyond ``max_stall_s`` latches STALL: the loop was frozen and the
        estimators, the reference and the coils are stale.  Every deadline skipped since
        the last tick is one missed deadline; ``max_overruns`` of them within
        ``overrun_window_s`` latch OVERRUN.  Both causes are gone once a whole window has
        passed without a missed deadline.
        """
        last = self._last_k
        self._last_k = k
        if lateness_s > self._max_stall_s:
            self._schedule_bad = True
            self._last_overrun_k = k
            self._latch(
                Fault.STALL,
                f"the control loop stalled for {lateness_s:.3f} s (limit "
                f"{self.cfg.max_stall_s:g} s, supervisor.max_stall_s)",
            )
        missed = k - last - 1 if last >= 0 else 0
        self._consecutive = missed == 0 and last >= 0
        if missed <= 0:
            if self._schedule_bad and k - self._last_overrun_k > self._window_ticks:
                self._schedule_bad = False
            return
        # Overrun events in the window, oldest first, as a ring of (slot, missed), with
        # their sum: O(1) per event however many deadlines one of them missed.
        n = self._budget
        slots, counts = self._event_slots, self._event_counts
        head, size, total = self._event_head, self._event_size, self._event_total
        window = self._window_ticks
        while size and (size == n or k - slots[head] > window):
            total -= counts[head]
            head = (head + 1) % n
            size -= 1
        tail = (head + size) % n
        slots[tail] = k
        counts[tail] = missed
        size += 1
        total += missed
        self._event_head, self._event_size, self._event_total = head, size, total
        self._last_overrun_k = k
        if total >= n:
            self._schedule_bad = True
            self._latch(
                Fault.OVERRUN,
                f"{total} missed deadlines within {self.cfg.overrun_window_s:g} s "
                f"(budget {n}; the last overrun missed {missed})",
            )

    def check_write(self, lateness_s: float) -> None:
        """Just before the command is written, ``lateness_s`` after the tick's deadline: a
        loop frozen inside the tick (between its read and its write) would otherwise send
        a command computed before the freeze.  Beyond ``max_stall_s``: STALL."""
        if lateness_s > self._max_stall_s:
            self._schedule_bad = True
            self._last_overrun_k = self._last_k
            self._latch(
                Fault.STALL,
                f"the control loop stalled for {lateness_s:.3f} s within a tick (limit "
                f"{self.cfg.max_stall_s:g} s, supervisor.max_stall_s)",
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
            if abs(z1) <= rng and abs(z2) <= rng and abs(z3) <= rng:  # False for NaN
                if abs(z1 + z2 + z3) <= common:
                    continue
                return (
                    Fault.MEASUREMENT_INCONSISTENT,
                    f"finger {f}: the three LVDTs disagree (common mode "
                    f"{(z1 + z2 + z3) * 1e3:.2f} mm > {common * 1e3:g} mm)",
                )
            if not (math.isfinite(z1) and math.isfinite(z2) and math.isfinite(z3)):
                return (Fault.MEASUREMENT_INVALID, f"finger {f}: an LVDT reading is not a number")
            return (Fault.MEASUREMENT_RANGE, f"finger {f}: an LVDT reads beyond {rng * 1e3:g} mm")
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

    def check_sensors(self, fingers: Sequence[FingerController], m: Measurement) -> None:
        """What the model allows to be seen of a sensor fault (docs/safety.md).

        A differential offset of one finger's LVDTs looks exactly like a tilt, so no
        single sample shows it; two things do.  A step in the measured tilt that departs
        from the line through the two ticks before by more than ``max_jump_deg`` (the
        coils cannot accelerate a finger that much in one tick: a sensor jumped).  And the
        three LVDTs' common mode, which the geometry fixes for every tilt: its residual,
        filtered over ``common_mode_time_s``, beyond ``common_mode_deg``.  Call it after
        the controller's step, on fresh readings only.
        """
        z = m.lvdt_m
        prev, prev2, cm_state = self._prev, self._prev2, self._cm
        consecutive = self._consecutive
        bellows_sum = self._forward.bellows_sum
        area, cm_per_m = self._area, self._cm_per_m
        alpha, cm_limit, max_jump2 = self._cm_alpha, self._cm_limit, self._max_jump2
        bad = False
        for f in range(N_FINGERS):
            fc = fingers[f]
            p1, p2 = fc.p1, fc.p2
            i = 2 * f
            a1, a2 = prev[i], prev[i + 1]
            if consecutive:
                e1 = p1 - 2.0 * a1 + prev2[i]
                e2 = p2 - 2.0 * a2 + prev2[i + 1]
                if e1 * e1 + e2 * e2 > max_jump2:  # False for NaN history
                    bad = True
                    self._latch_jump(f, e1, e2)
            prev2[i], prev2[i + 1] = a1, a2
            prev[i], prev[i + 1] = p1, p2
            b = COILS_PER_FINGER * f
            r = ((z[b] + z[b + 1] + z[b + 2]) / area - bellows_sum(p1, p2)) * cm_per_m
            if r - r != 0.0:  # NaN or infinite: nothing to filter
                continue
            cm = cm_state[f]
            cm += alpha * (r - cm)
            cm_state[f] = cm
            if cm > cm_limit or cm < -cm_limit:
                bad = True
                self._latch_common_mode(f, cm)
        self._sensor_bad = bad

    def _latch_jump(self, finger: int, e1: float, e2: float) -> None:
        self._latch(
            Fault.MEASUREMENT_JUMP,
            f"finger {finger}: the measured tilt jumped "
            f"{math.degrees(math.sqrt(e1 * e1 + e2 * e2)):.2f} deg in one tick "
            f"(limit {self.cfg.max_jump_deg:g} deg): a sensor, not the finger",
        )

    def _latch_common_mode(self, finger: int, cm: float) -> None:
        self._latch(
            Fault.MEASUREMENT_INCONSISTENT,
            f"finger {finger}: the LVDTs' common mode is off the geometry's by "
            f"{math.degrees(cm):.2f} deg of tilt ({cm * self._d * self._area * 3e3:.2f} mm in "
            f"all; limit {self.cfg.common_mode_deg:g} deg): an LVDT offset or gain error",
        )

    def sensors_lost(self) -> None:
        """No fresh reading this tick: the tilt history no longer follows tick by tick."""
        self._consecutive = False
        for i in range(2 * N_FINGERS):
            self._prev[i] = math.nan

    def _latch_envelope(self, finger: int, p1: float, p2: float) -> None:
        self._latch(
            Fault.ENVELOPE,
            f"finger {finger}: alpha {alpha_deg(p1, p2):.1f} deg beyond the envelope "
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
