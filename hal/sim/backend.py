"""The ``sim`` backend: three simulated fingers behind the same HAL seam as the real gripper.

Time is simulated: each ``read`` advances every finger by exactly one control period
(``1 / control.rate_hz``) under the coil commands due at that tick (after the dead time),
then samples the LVDTs.  So simulated time is ``ticks * period`` whether the loop runs in
real time or as fast as the machine allows (batch), and a run is deterministic for a seed.
``write`` holds a command; it enters the dead-time line at the next ``read``.

Ground truth for metrics and tests: ``true_state(finger)`` and ``time_s``.  ``open`` starts
a fresh experiment (initial pose at rest, coils off, time 0, the seeded streams rewound).
``hal.sim.fingers`` makes the plant differ from the configuration (docs/design.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any, ClassVar

from mypy_extensions import mypyc_attr

from hal.backend import Backend, BackendContext, Diagnostics
from hal.errors import HalFault, HalFaultError
from hal.model.kinematics import tilt_from_polar
from hal.model.params import FingerParams
from hal.sim.actuator import Actuators, check_gain_table, draw_gain_factors
from hal.sim.config import SimConfig, SimFinger
from hal.sim.faults import FaultSchedule
from hal.sim.plant import FingerPlant
from hal.sim.sensor import ElectricalPickup, LvdtArray
from hal.types import N_FINGERS, CoilCommand, Measurement


@mypyc_attr(allow_interpreted_subclasses=True)  # faults injected by deriving (tests)
class SimBackend(Backend):
    """Simulated gripper: plants, actuators and LVDTs of ``hal.sim``.

    ``finger`` is the configured finger, ``fingers`` optionally each finger's configured
    parameters (default: ``finger`` for all); the plant of finger ``f`` runs those with
    the non-null overrides of ``hal.sim.fingers[f]`` (``plant_params``).
    """

    name: ClassVar[str] = "sim"
    config_class: ClassVar[type[Any] | None] = SimConfig

    def __init__(
        self,
        finger: FingerParams,
        rate_hz: float,
        sim: SimConfig | None = None,
        *,
        read_timeout_s: float = 0.01,
        fingers: Sequence[FingerParams] | None = None,
    ) -> None:
        super().__init__(read_timeout_s)
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate must be a finite number > 0 Hz, got {rate_hz}")
        self.sim = SimConfig() if sim is None else sim
        problems = self.sim.all_problems()
        if problems:
            raise ValueError("; ".join(f"hal.sim.{key}: {msg}" for key, msg in problems))
        configured = (finger,) * N_FINGERS if fingers is None else tuple(fingers)
        if len(configured) != N_FINGERS:
            raise ValueError(f"need {N_FINGERS} fingers' parameters, got {len(configured)}")
        self.finger = finger
        built = tuple(self.sim.finger_as_built(f) for f in range(N_FINGERS))
        #: What each finger's plant runs: its configured parameters with the overrides of
        #: ``hal.sim.fingers`` (the truth a commissioning tool estimates).
        self.plant_params = tuple(_as_built(p, b) for p, b in zip(configured, built, strict=True))
        self.period_s = 1.0 / rate_hz
        self._ticks = 0
        gains = (
            check_gain_table(self.sim.coil_gain_errors)
            if self.sim.coil_gain_errors is not None
            else draw_gain_factors(self.sim.seed, self.sim.coil_gain_error_max)
        )
        self.actuators = Actuators(
            finger.coil_force_n,
            gains,
            self.sim.dead_time_ticks,
            finger_force_n=tuple(p.coil_force_n for p in self.plant_params),
            bellows=tuple(_triple(b.coil_bellows) for b in built),
            signs=tuple(_coil_signs(b) for b in built),
        )
        self.plants = tuple(
            FingerPlant(
                params,
                self.period_s,
                substeps=self.sim.substeps,
                lag_s=self.sim.actuator_lag_s if b.actuator_lag_s is None else b.actuator_lag_s,
            )
            for params, b in zip(self.plant_params, built, strict=True)
        )
        self.lvdt = self._make_lvdt()
        self._faults = FaultSchedule(self.sim.faults)
        self.reset()

    @classmethod
    def create(cls, section: Any, context: BackendContext) -> SimBackend:
        """The simulated gripper of ``hal.sim`` (``SimConfig``) and the context."""
        return cls(
            context.finger,
            context.rate_hz,
            section,
            read_timeout_s=context.read_timeout_s,
            fingers=context.fingers or None,
        )

    def _make_lvdt(self) -> LvdtArray:
        s = self.sim
        built = [s.finger_as_built(f) for f in range(N_FINGERS)]
        pickup = ElectricalPickup(
            s.disturbance_amplitude_m,
            s.disturbance_frequency_hz,
            s.disturbance_harmonic_fraction,
            s.seed,
        )
        return LvdtArray(
            self.finger,
            seed=s.seed,
            noise_m=s.lvdt_noise_m,
            quantize=s.lvdt_quantization,
            pickup=pickup,
            crosstalk_m_per_n=s.coil_crosstalk_m_per_n,
            bellows=tuple(_triple(b.lvdt_bellows) for b in built),
            signs=tuple(_triple_f(-1.0 if r else 1.0 for r in b.lvdt_reversed) for b in built),
            gains=tuple(_triple_f(b.lvdt_gain) for b in built),
            offsets_m=tuple(_triple_f(b.lvdt_offset_m) for b in built),
        )

    # -- experiment ----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the initial pose at rest, coils off, time 0, noise streams rewound."""
        for plant, (alpha_deg, phi_deg) in zip(self.plants, self.sim.initial_pose_deg, strict=True):
            plant.set_state(tilt_from_polar(math.radians(alpha_deg), math.radians(phi_deg)))
        self.actuators.reset()
        self.lvdt = self._make_lvdt()
        self._ticks = 0

    @property
    def time_s(self) -> float:
        """Simulated time since the experiment started [s]: ticks x period."""
        return self._ticks * self.period_s

    @property
    def ticks(self) -> int:
        """Control periods simulated so far."""
        return self._ticks

    def true_state(self, finger: int) -> tuple[float, float, float, float]:
        """Ground truth ``(p1, p2, v1, v2)`` of ``finger``: tilt vector and its rate [1/s]."""
        plant = self.plants[finger]
        return (plant.p1, plant.p2, plant.v1, plant.v2)

    def coil_forces_n(self, finger: int) -> tuple[float, float, float]:
        """The (lagged) forces [N] of ``finger``'s three coils now."""
        return self.plants[finger].forces_n

    def diagnostics(self) -> Diagnostics:
        """Simulated time and the scheduled faults (``hal.sim.faults``) active at it."""
        active = self._faults.active(self.time_s)
        return {
            "time_s": round(self.time_s, 6),
            "faults_scheduled": len(self._faults),
            "faults_active": len(active),
            "active_faults": ", ".join(active),
        }

    # -- Backend ---------------------------------------------------------------------------------
    def _open(self) -> None:
        self.reset()

    def _read(self, out: Measurement, timeout_s: float) -> bool:  # noqa: ARG002 - never waits
        """Advance one period, then sample; never blocks, so ``timeout_s`` is not needed."""
        act = self.actuators
        act.advance()
        plants, coil, force = self.plants, act.coil, act.force_n
        try:
            plants[0].step(coil[0], force[0])
            plants[1].step(coil[1], force[1])
            plants[2].step(coil[2], force[2])
        except ValueError as exc:  # math domain error: |p| reached 1
            raise HalFaultError(
                HalFault.SIM_DIVERGED,
                f"a simulated finger left the hemisphere at t = {self.time_s:g} s",
            ) from exc
        self._ticks += 1
        t = self._ticks * self.period_s
        self.lvdt.measure(plants, t, out.lvdt_m)
        out.t_s = t
        out.seq = self._ticks
        if self._faults:
            return self._faults.apply(t, out)
        return True

    def _write(self, command: CoilCommand) -> None:
        self.actuators.write(command)

    def _close(self) -> None:
        pass


def _as_built(configured: FingerParams, built: SimFinger) -> FingerParams:
    """``configured`` with the non-null parameter overrides of ``built``."""
    overrides: dict[str, float] = {}
    if built.bending_stiffness_nm_per_rad is not None:
        overrides["bending_stiffness_nm_per_rad"] = built.bending_stiffness_nm_per_rad
    if built.damping_nms_per_rad is not None:
        overrides["damping_nms_per_rad"] = built.damping_nms_per_rad
    if built.coil_force_n is not None:
        overrides["coil_force_n"] = built.coil_force_n
    return dataclasses.replace(configured, **overrides) if overrides else configured


def _coil_signs(built: SimFinger) -> tuple[float, float, float]:
    """Per physical coil channel: +1 as built, -1 reversed (pulls), 0 dead."""
    return _triple_f(
        0.0 if dead else (-1.0 if rev else 1.0)
        for rev, dead in zip(built.coil_reversed, built.coil_dead, strict=True)
    )


def _triple(values: Sequence[int]) -> tuple[int, int, int]:
    a, b, c = values
    return (int(a), int(b), int(c))


def _triple_f(values: Iterable[float]) -> tuple[float, float, float]:
    a, b, c = tuple(values)
    return (float(a), float(b), float(c))
