"""The whole configuration of gripperd: one YAML file, every key typed and documented.

Each section is declared next to the code it configures; this module assembles them and
checks the rules that span sections (the controller's authority, the bus budget, ...).
See config/README.md (generated from these declarations) for every key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from gripperd.calibration.config import CalibrationConfig
from gripperd.config.loader import load_file, load_text
from gripperd.config.settings import Setting
from gripperd.control.config import ControlConfig, ReferenceConfig
from gripperd.control.gripper import weakest_torque_fraction
from gripperd.daemon.config import (
    MAX_RECORD_BYTES,
    DaemonConfig,
    RealtimeConfig,
    RecordConfig,
)
from gripperd.estimation.config import EstimatorConfig, InputFilterConfig
from gripperd.logs import LogConfig
from gripperd.loop.config import LoopConfig
from gripperd.protocol.config import ControlSocketConfig
from gripperd.protocol.record_format import RECORD_BYTES_PER_TICK
from gripperd.safety.config import SupervisorConfig
from hal.can.config import CanConfig, budget_problems
from hal.keys import param, section, sections_of
from hal.model.fingers import FingerSetup, finger_params, setups_of
from hal.model.params import FingerParams
from hal.registry import available_backends, plugin_sections
from hal.sim.config import SimConfig

#: Longest time a lost measurement may go without a fault [s], read timeouts included.
MAX_STALE_S = 1.0


@dataclass(frozen=True, slots=True)
class HalConfig:
    """Which backend reads the LVDTs and drives the coils, and its settings."""

    backend: str = param(
        "sim", doc="Backend name: 'sim' (simulated gripper) or 'can' (python-can bus to the node)"
    )
    read_timeout_s: float = param(
        0.01,
        doc="A read that brings no measurement within this time fails (the loop waits: "
        "at most 0.5 s, half the systemd watchdog)",
        unit="s",
        gt=0,
        le=0.5,
    )
    sim: SimConfig = section(
        SimConfig, doc="The simulated gripper (backend 'sim', and the plant of 'gripperd node')"
    )
    can: CanConfig = section(CanConfig, doc="The CAN link (backend 'can' and 'gripperd node')")
    plugins: Mapping[str, Any] = sections_of(
        plugin_sections,
        doc="The sections of backends other packages register (entry point "
        "gripperd.backends), each under its name: hal.<name>",
    )

    def section(self, name: str) -> Any:
        """The section of backend ``name`` (None for a backend that takes none)."""
        if name == "sim":
            return self.sim
        if name == "can":
            return self.can
        return self.plugins.get(name)

    def validate(self) -> list[tuple[str, str]]:
        names = available_backends()
        if self.backend not in names:
            return [
                ("backend", f"unknown backend {self.backend!r}; valid: {', '.join(sorted(names))}")
            ]
        return []


@dataclass(frozen=True, slots=True)
class GripperdConfig:
    """The root of the YAML file."""

    finger: FingerParams = section(
        FingerParams, doc="Physical parameters of every finger (SI); fingers: overrides them"
    )
    fingers: tuple[FingerSetup, ...] = param(
        (),
        doc="Per finger (entry f = finger f): overrides of finger:'s dynamics, the coil and "
        "LVDT channel maps, the LVDT calibration and the coil gains (docs/commissioning.md)",
        max_length=3,
    )
    control: ControlConfig = section(ControlConfig, doc="The simplex sliding-mode controller")
    reference: ReferenceConfig = section(ReferenceConfig, doc="Reference generation and envelope")
    estimator: EstimatorConfig = section(EstimatorConfig, doc="Velocity estimation")
    input_filter: InputFilterConfig = section(InputFilterConfig, doc="LVDT input filter (Fig. 7)")
    loop: LoopConfig = section(LoopConfig, doc="The fixed-rate loop")
    supervisor: SupervisorConfig = section(
        SupervisorConfig, doc="The safety supervisor: coils off and a latched fault on any doubt"
    )
    realtime: RealtimeConfig = section(
        RealtimeConfig, doc="Real-time set-up of the process (refusals are one warning)"
    )
    daemon: DaemonConfig = section(DaemonConfig, doc="The daemon's states and commands")
    control_socket: ControlSocketConfig = section(
        ControlSocketConfig, doc="The operators' control socket (docs/control-protocol.md)"
    )
    record: RecordConfig = section(RecordConfig, doc="Recordings of per-tick data")
    calibration: CalibrationConfig = section(
        CalibrationConfig, doc="The calibration file and the wiring pulses' limits"
    )
    hal: HalConfig = section(HalConfig, doc="Hardware abstraction layer")
    log: LogConfig = section(LogConfig, doc="Logging")

    @property
    def setups(self) -> tuple[FingerSetup, FingerSetup, FingerSetup]:
        """Every finger's entry of ``fingers:`` (the defaults where none is given)."""
        return setups_of(self.fingers)

    @property
    def finger_params(self) -> tuple[FingerParams, FingerParams, FingerParams]:
        """Every finger's parameters: ``finger:`` with its ``fingers:`` overrides."""
        return finger_params(self.finger, self.fingers)

    @property
    def coil_acceleration_rad_s2(self) -> float:
        """The largest acceleration one coil gives a straight finger, at the force level."""
        fastest = max(f.coil_acceleration_rad_s2 for f in self.finger_params)
        return fastest * self.control.force_fraction

    def validate(self) -> list[tuple[str, str]]:
        problems = (
            authority_problems(self)
            + _fifo_spin_problems(self)
            + supervisor_problems(self)
            + _record_memory_problems(self)
        )
        if self.hal.backend == "can":
            problems += budget_problems(self.hal.can, self.control.rate_hz)
        return problems


def _fifo_spin_problems(cfg: GripperdConfig) -> list[tuple[str, str]]:
    """SCHED_FIFO with a loop that never sleeps starves the CPU's kernel threads."""
    spins_whole_period = cfg.loop.sleep == "sleep_spin" and cfg.loop.spin_s >= cfg.control.period_s
    if cfg.realtime.sched_fifo_priority > 0 and spins_whole_period:
        return [
            (
                "realtime.sched_fifo_priority",
                f"SCHED_FIFO with loop.sleep: sleep_spin and loop.spin_s "
                f"{cfg.loop.spin_s * 1e6:g} us >= the {cfg.control.period_s * 1e6:g} us period "
                "never sleeps: it starves the kernel's threads on that CPU and gets RT-throttled; "
                "use loop.sleep: sleep (or a short spin_s) with SCHED_FIFO",
            )
        ]
    return []


def supervisor_problems(cfg: GripperdConfig) -> list[tuple[str, str]]:
    """Supervisor limits that mean something only at the loop's rate: none may be off."""
    problems: list[tuple[str, str]] = []
    sup, rate_hz = cfg.supervisor, cfg.control.rate_hz
    window_ticks = max(1, round(sup.overrun_window_s * rate_hz))
    if sup.max_overruns > window_ticks:
        problems.append(
            (
                "supervisor.max_overruns",
                f"{sup.max_overruns} overruns within overrun_window_s {sup.overrun_window_s:g} s "
                f"can never happen at {rate_hz:g} Hz ({window_ticks} ticks in the window): the "
                f"budget would be off; at most {window_ticks}, or a longer window",
            )
        )
    tick_s = max(cfg.control.period_s, cfg.hal.read_timeout_s)
    stale_s = sup.stale_ticks * tick_s
    if stale_s > MAX_STALE_S:
        problems.append(
            (
                "supervisor.stale_ticks",
                f"{sup.stale_ticks} ticks of up to {tick_s * 1e3:g} ms each (the period or "
                f"hal.read_timeout_s, whichever is longer) leave a lost measurement without a "
                f"fault for {stale_s:g} s; at most {MAX_STALE_S:g} s: "
                f"{math.floor(MAX_STALE_S / tick_s)} ticks",
            )
        )
    return problems + _sensor_check_problems(cfg)


#: How many ticks' worth of the coils' acceleration a tilt jump must exceed to be no motion.
JUMP_AUTHORITY_FACTOR = 3.0


def _sensor_check_problems(cfg: GripperdConfig) -> list[tuple[str, str]]:
    """The stall and jump checks must leave room for what the loop and the coils can do."""
    problems: list[tuple[str, str]] = []
    sup, period = cfg.supervisor, cfg.control.period_s
    if sup.max_stall_s < 2.0 * period:
        problems.append(
            (
                "supervisor.max_stall_s",
                f"{sup.max_stall_s:g} s is less than two periods ({2e3 * period:g} ms): "
                "ordinary lateness would latch STALL",
            )
        )
    accel = cfg.coil_acceleration_rad_s2
    least_deg = math.degrees(JUMP_AUTHORITY_FACTOR * accel * period * period)
    if sup.max_jump_deg < least_deg:
        problems.append(
            (
                "supervisor.max_jump_deg",
                f"{sup.max_jump_deg:g} deg is within what the coils can move a finger in one "
                f"tick at {cfg.control.rate_hz:g} Hz ({JUMP_AUTHORITY_FACTOR:g} x "
                f"{accel:.0f} rad/s^2 x period^2 = {least_deg:.3g} deg): real motion would "
                f"latch MEASUREMENT_JUMP; at least {least_deg:.3g} deg, or a higher rate",
            )
        )
    return problems


def _record_memory_problems(cfg: GripperdConfig) -> list[tuple[str, str]]:
    """A recording is buffered in memory: ``rate x seconds x bytes per tick`` is bounded."""
    rate_hz, seconds = cfg.control.rate_hz, cfg.record.max_seconds
    size = rate_hz * seconds * RECORD_BYTES_PER_TICK
    if size <= MAX_RECORD_BYTES:
        return []
    longest = MAX_RECORD_BYTES / (rate_hz * RECORD_BYTES_PER_TICK)
    return [
        (
            "record.max_seconds",
            f"{seconds:g} s at {rate_hz:g} Hz takes {size / 2**20:.0f} MiB of memory "
            f"({RECORD_BYTES_PER_TICK} bytes per tick); at most {MAX_RECORD_BYTES >> 20} MiB: "
            f"{math.floor(longest)} s at this rate",
        )
    ]


def authority_problems(cfg: GripperdConfig) -> list[tuple[str, str]]:
    """The reaching condition ``|tau_i| / 2 > |xi|`` (docs/design.md) for the worst reference,
    on every finger, against its weakest coil (``fingers[f].coil_gains``).

    Half a coil torque must cover the elastic load at the envelope's edge, the oil damping
    at full reference speed, the centripetal term and the reference acceleration.
    """
    for n, (f, setup) in enumerate(zip(cfg.finger_params, cfg.setups, strict=True)):
        c = cfg.control
        weakest = weakest_torque_fraction(c.force_fraction, setup.coil_gains, c.coil_compensation)
        problems = _finger_authority(cfg, f, weakest, min(setup.coil_gains))
        if problems:
            if cfg.fingers:
                problems = [(key, f"finger {n}: {text}") for key, text in problems]
            return problems
    return []


def _finger_authority(
    cfg: GripperdConfig, f: FingerParams, torque_fraction: float, weakest_gain: float
) -> list[tuple[str, str]]:
    inertia = f.inertia_kgm2
    half_coil = 0.5 * f.coil_torque_nm * torque_fraction
    alpha_max = math.radians(cfg.reference.max_alpha_deg)
    elastic = f.bending_stiffness_nm_per_rad * alpha_max * math.cos(alpha_max)
    weak = f" with its weakest coil at {weakest_gain:g} of coil_force_n" if weakest_gain < 1 else ""
    if elastic >= half_coil:
        holdable_rad = f.max_alpha_for_authority_rad(torque_fraction)
        return [
            (
                "reference.max_alpha_deg",
                f"the bellows' restoring torque at {cfg.reference.max_alpha_deg:g} deg "
                f"({elastic:.4g} N m) exceeds half a coil torque ({half_coil:.4g} N m{weak}): "
                f"the finger cannot be held there; lower it to at most "
                f"{math.degrees(holdable_rad * 0.95):.1f} deg",
            )
        ]
    v = cfg.reference.max_speed_rad_s
    damping = f.damping_nms_per_rad * v
    centripetal = inertia * math.sin(alpha_max) * v * v
    left = (half_coil - elastic - damping - centripetal) / inertia
    if cfg.reference.max_accel_rad_s2 >= left:
        return [
            (
                "reference.max_accel_rad_s2",
                f"{cfg.reference.max_accel_rad_s2:g} rad/s^2 exceeds what half a coil torque"
                f"{weak} leaves at the envelope edge ({left:.4g} rad/s^2 after elastic "
                f"{elastic:.3g} N m, damping {damping:.3g} N m, centripetal "
                f"{centripetal:.3g} N m); lower it, or reference.max_alpha_deg or "
                f"reference.max_speed_rad_s",
            )
        ]
    return []


def load_config(path: str | Path, settings: Sequence[Setting] = ()) -> GripperdConfig:
    """Load and validate a configuration file with the command line's ``--set`` values
    (``gripperd.config.settings``), or raise ``ConfigError``."""
    return load_file(GripperdConfig, path, settings)


def load_config_text(
    text: str, source: str = "<string>", settings: Sequence[Setting] = ()
) -> GripperdConfig:
    """Load and validate configuration text (and ``settings``), or raise ``ConfigError``."""
    return load_text(GripperdConfig, text, source, settings)
