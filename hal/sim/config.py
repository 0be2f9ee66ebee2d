"""Configuration of the simulated gripper (``hal.sim:``): actuator and sensor non-idealities.

The finger's physics is ``finger:`` (``FingerParams``) and the control period is
``control.rate_hz``; this section only adds what makes the simulated gripper imperfect,
as the paper's real one was: uncertain coil gains, a lag and dead time in the actuators,
LVDT noise, quantisation and an electrical disturbance (Fig. 6); and, per finger
(``fingers``, ``SimFinger``), a plant that differs from the configuration and is wired
wrong in known ways (docs/design.md, *Wiring faults*), to test commissioning against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hal.errors import HalFault
from hal.keys import param
from hal.types import N_FINGERS

#: The straight finger, three times: ``[alpha_deg, phi_deg]`` per finger.
REST_POSE_DEG: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))

#: Largest initial tilt accepted [deg]: the bellows' workspace is far smaller than 90 deg.
MAX_INITIAL_ALPHA_DEG = 80.0


_CODES = frozenset(str(code) for code in HalFault)
_CODES_TEXT = ", ".join(str(code) for code in HalFault)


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
        doc="hal_fault: the HalFaultError code (a hal.errors.HalFault, as the can "
        "backend's: bus_off, heartbeat_timeout, estop, node_leak, ...)",
    )

    def validate(self) -> list[tuple[str, str]]:
        if self.kind == "hal_fault" and self.code not in _CODES:
            return [("code", f"{self.code!r} is not a backend fault code: one of {_CODES_TEXT}")]
        return []


#: A correctly wired finger: physical channel j is bellow j.
IDENTITY_CHANNELS: tuple[int, int, int] = (1, 2, 3)
_NO: tuple[bool, bool, bool] = (False, False, False)


def _permutation_problem(key: str, value: tuple[int, ...]) -> list[tuple[str, str]]:
    if sorted(value) == [1, 2, 3]:
        return []
    listed = ", ".join(str(x) for x in value)
    return [(key, f"must be a permutation of 1, 2, 3 (each bellow once), got [{listed}]")]


@dataclass(frozen=True, slots=True)
class SimFinger:
    """One finger of the simulated plant as built (an entry of ``hal.sim.fingers``).

    The defaults are a correctly built finger; docs/design.md, *Wiring faults*, gives the
    exact semantics a calibration tool inverts.
    """

    bending_stiffness_nm_per_rad: float | None = param(
        None,
        doc="The plant's true bending stiffness of this finger; null: finger's",
        unit="N m/rad",
        ge=0,
        le=100,
    )
    damping_nms_per_rad: float | None = param(
        None,
        doc="The plant's true damping of this finger; null: finger's",
        unit="N m s/rad",
        ge=0,
        le=10,
    )
    coil_force_n: float | None = param(
        None,
        doc="The true full-level force of this finger's coils; null: finger's",
        unit="N",
        gt=0,
        le=1000,
    )
    actuator_lag_s: float | None = param(
        None,
        doc="The true coil lag of this finger; null: hal.sim.actuator_lag_s",
        unit="s",
        ge=0,
        le=1,
    )
    coil_bellows: tuple[int, int, int] = param(
        IDENTITY_CHANNELS,
        doc="Physical coil channel j (as commanded) pushes bellow coil_bellows[j-1]: a "
        "permutation of 1, 2, 3",
        ge=1,
        le=3,
        length=3,
    )
    coil_reversed: tuple[bool, bool, bool] = param(
        _NO,
        doc="Physical coil channel j is wired reversed: it pulls its bellow (torque -tau)",
        length=3,
    )
    coil_dead: tuple[bool, bool, bool] = param(
        _NO, doc="Physical coil channel j gives no force at all (an open circuit)", length=3
    )
    lvdt_bellows: tuple[int, int, int] = param(
        IDENTITY_CHANNELS,
        doc="Physical LVDT channel j (as read) measures bellow lvdt_bellows[j-1]: a "
        "permutation of 1, 2, 3",
        ge=1,
        le=3,
        length=3,
    )
    lvdt_reversed: tuple[bool, bool, bool] = param(
        _NO, doc="Physical LVDT channel j reads the negative displacement", length=3
    )
    lvdt_gain: tuple[float, float, float] = param(
        (1.0, 1.0, 1.0),
        doc="Scale error of physical LVDT channel j: reading = gain x true (1 = exact)",
        unit="",
        gt=0,
        le=10,
        length=3,
    )
    lvdt_offset_m: tuple[float, float, float] = param(
        (0.0, 0.0, 0.0),
        doc="Zero offset of physical LVDT channel j, added after the gain (at the control "
        "bellow, before quantisation)",
        unit="m",
        ge=-0.1,
        le=0.1,
        length=3,
    )

    def validate(self) -> list[tuple[str, str]]:
        """Rules the per-key bounds cannot express: ``(key, message)`` pairs."""
        problems = _permutation_problem("coil_bellows", self.coil_bellows)
        problems += _permutation_problem("lvdt_bellows", self.lvdt_bellows)
        for key in ("coil_reversed", "coil_dead", "lvdt_reversed", "lvdt_gain", "lvdt_offset_m"):
            if len(getattr(self, key)) != 3:
                problems.append((key, "must have 3 entries, one per physical channel"))
        if len(self.lvdt_gain) == 3 and not all(
            g > 0.0 and math.isfinite(g) for g in self.lvdt_gain
        ):
            problems.append(("lvdt_gain", "each gain must be finite and > 0"))
        if len(self.lvdt_offset_m) == 3 and not all(math.isfinite(x) for x in self.lvdt_offset_m):
            problems.append(("lvdt_offset_m", "each offset must be finite"))
        return problems

    def describe(self) -> str:
        """What differs from a correctly built finger, in words ("" if nothing)."""
        parts = []
        for key, label, scale in (
            ("bending_stiffness_nm_per_rad", "stiffness {:g} N m/rad", 1.0),
            ("damping_nms_per_rad", "damping {:g} N m s/rad", 1.0),
            ("coil_force_n", "coil force {:g} N", 1.0),
            ("actuator_lag_s", "lag {:g} ms", 1e3),
        ):
            value = getattr(self, key)
            if value is not None:
                parts.append(label.format(value * scale))
        if tuple(self.coil_bellows) != IDENTITY_CHANNELS:
            parts.append("coils -> bellows " + " ".join(str(b) for b in self.coil_bellows))
        for key, what in (("coil_reversed", "reversed"), ("coil_dead", "dead")):
            channels = [str(j + 1) for j, x in enumerate(getattr(self, key)) if x]
            if channels:
                parts.append(f"coil {','.join(channels)} {what}")
        if tuple(self.lvdt_bellows) != IDENTITY_CHANNELS:
            parts.append("LVDTs -> bellows " + " ".join(str(b) for b in self.lvdt_bellows))
        reversed_lvdts = [str(j + 1) for j, x in enumerate(self.lvdt_reversed) if x]
        if reversed_lvdts:
            parts.append(f"LVDT {','.join(reversed_lvdts)} reversed")
        if any(g != 1.0 for g in self.lvdt_gain):
            parts.append("LVDT gains " + " ".join(f"{g:g}" for g in self.lvdt_gain))
        if any(self.lvdt_offset_m):
            parts.append(
                "LVDT offsets " + " ".join(f"{x * 1e6:g}" for x in self.lvdt_offset_m) + " um"
            )
        return ", ".join(parts)


#: A correctly built finger (the entry of a finger ``hal.sim.fingers`` does not list).
NOMINAL_FINGER = SimFinger()


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The simulated gripper: one seeded, deterministic experiment per configuration."""

    seed: int = param(
        0,
        doc="Seed of every random draw (coil gains, disturbance phases, LVDT noise)",
        ge=0,
        le=2**32 - 1,
    )
    coil_gain_error_max: float = param(
        0.0,
        doc="Each coil's gain factor is drawn uniformly in [1 - e, 1 + e] (e.g. 0.3)",
        unit="fraction",
        ge=0,
        lt=1,
    )
    coil_gain_errors: tuple[tuple[float, float, float], ...] | None = param(
        None,
        doc="Explicit gain factors per finger, per coil (1 = nominal); null: draw from seed",
        unit="",
        gt=0,
        le=2,
        length=3,
        inner_length=3,
    )
    actuator_lag_s: float = param(
        0.001, doc="Time constant of each coil force's first-order lag", unit="s", ge=0, le=1
    )
    dead_time_ticks: int = param(
        1,
        doc="Whole control ticks between a command and its effect",
        unit="ticks",
        ge=0,
        le=1000,
    )
    lvdt_noise_m: float = param(
        0.0, doc="RMS white noise on each LVDT (at the control bellow)", unit="m", ge=0, le=1e-3
    )
    lvdt_quantization: bool = param(
        True, doc="Round each LVDT reading to whole counts (1 / finger.lvdt_counts_per_m)"
    )
    disturbance_amplitude_m: float = param(
        0.0,
        doc="Amplitude of the electrical pickup on each LVDT (mains hum; per channel a "
        "seeded phase and a gain in [0.5, 1], so it is not common mode)",
        unit="m",
        ge=0,
        le=0.1,
    )
    disturbance_frequency_hz: float = param(
        50.0, doc="Fundamental frequency of the electrical pickup", unit="Hz", gt=0, le=1e5
    )
    disturbance_harmonic_fraction: float = param(
        0.3,
        doc="Third-harmonic amplitude of the pickup, relative to the fundamental",
        unit="fraction",
        ge=0,
        le=10,
    )
    coil_crosstalk_m_per_n: float = param(
        0.0,
        doc="Magnetic crosstalk: offset of a coil's own LVDT per newton of its force",
        unit="m/N",
        ge=-1e-3,
        le=1e-3,
    )
    initial_pose_deg: tuple[tuple[float, float], ...] = param(
        REST_POSE_DEG,
        doc="Initial [alpha, phi] of each finger, at rest (alpha in [0, 80))",
        unit="deg",
        ge=-360,
        le=360,
        length=3,
        inner_length=2,
    )
    faults: tuple[SimFault, ...] = param(
        (),
        doc="Scheduled sensor and link faults (each: kind, finger, start_s, duration_s, "
        "offset_m, code; see hal/sim/faults.py), to train operators and test the supervisor",
        max_length=64,
    )
    fingers: tuple[SimFinger, ...] = param(
        (),
        doc="The plant as built, per finger (entry i: finger i; missing entries and keys: "
        "a correctly built finger): true parameters, coil and LVDT wiring faults, LVDT "
        "gains and offsets (docs/design.md, Wiring faults), to test commissioning against",
        max_length=N_FINGERS,
    )
    substeps: int = param(
        1,
        doc="Plant RK4 steps per control tick; 1 at 2 kHz stays within 3e-7 (tilt) of an "
        "exact solution over 0.1 s of full-force switching, error / 16 per doubling; each "
        "costs tick time, so at most 32",
        ge=1,
        le=32,
    )

    def validate(self) -> list[tuple[str, str]]:
        """Rules the per-key bounds cannot express: ``(key, message)`` pairs."""
        problems: list[tuple[str, str]] = []
        if len(self.initial_pose_deg) != 3 or any(len(p) != 2 for p in self.initial_pose_deg):
            problems.append(("initial_pose_deg", "must be 3 pairs [alpha_deg, phi_deg]"))
        else:
            for f, (alpha, phi) in enumerate(self.initial_pose_deg):
                if not (math.isfinite(phi) and 0.0 <= alpha < MAX_INITIAL_ALPHA_DEG):
                    problems.append(
                        (
                            "initial_pose_deg",
                            f"finger {f}: alpha must be in [0, {MAX_INITIAL_ALPHA_DEG:g}) deg "
                            f"and phi finite, got [{alpha:g}, {phi:g}]",
                        )
                    )
        gains = self.coil_gain_errors
        if gains is not None and (
            len(gains) != 3 or any(len(g) != 3 or not all(x > 0.0 for x in g) for g in gains)
        ):
            problems.append(("coil_gain_errors", "must be 3 lists of 3 gain factors > 0"))
        if len(self.fingers) > N_FINGERS:
            problems.append(("fingers", f"at most {N_FINGERS} entries, one per finger"))
        return problems

    def finger_as_built(self, index: int) -> SimFinger:
        """Finger ``index``'s entry of ``fingers`` (a correctly built finger if none)."""
        return self.fingers[index] if index < len(self.fingers) else NOMINAL_FINGER

    def all_problems(self) -> list[tuple[str, str]]:
        """``validate`` and every ``fingers`` entry's, keys relative to ``hal.sim``
        (``fingers[1].coil_bellows``): for a ``SimConfig`` built in code, not loaded."""
        problems = self.validate()
        for i, entry in enumerate(self.fingers):
            problems += [(f"fingers[{i}].{key}", msg) for key, msg in entry.validate()]
        return problems
