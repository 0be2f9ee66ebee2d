"""The whole configuration of gripperd: one YAML file, every key typed and documented.

Each section is declared next to the code it configures; this module assembles them and
checks the rules that span sections (the controller's authority, the bus budget, ...).
See config/README.md (generated from these declarations) for every key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from gripperd.can.config import CanConfig, budget_problems
from gripperd.config.fields import param, section
from gripperd.config.loader import load_file, load_text
from gripperd.control.config import ControlConfig, ReferenceConfig
from gripperd.daemon.rt_config import RealtimeConfig
from gripperd.daemon.service_config import DaemonConfig, RecordConfig
from gripperd.daemon.socket_config import ControlSocketConfig
from gripperd.daemon.supervisor import SupervisorConfig
from gripperd.estimation.config import EstimatorConfig, InputFilterConfig
from gripperd.loop.config import LoopConfig
from gripperd.model.params import FingerParams
from hal.sim.config import SimConfig


@dataclass(frozen=True, slots=True)
class HalConfig:
    """Which backend reads the LVDTs and drives the coils, and its settings."""

    backend: str = param(
        "sim", doc="Backend name: 'sim' (simulated gripper) or 'can' (python-can bus to the node)"
    )
    read_timeout_s: float = param(
        0.01, doc="A read that brings no measurement within this time fails", unit="s", gt=0
    )
    sim: SimConfig = section(
        SimConfig, doc="The simulated gripper (backend 'sim', and the plant of 'gripperd node')"
    )
    can: CanConfig = section(CanConfig, doc="The CAN link (backend 'can' and 'gripperd node')")

    def validate(self) -> list[tuple[str, str]]:
        from hal.registry import available_backends  # noqa: PLC0415 - avoids an import cycle

        names = available_backends()
        if self.backend not in names:
            return [
                ("backend", f"unknown backend {self.backend!r}; valid: {', '.join(sorted(names))}")
            ]
        return []


@dataclass(frozen=True, slots=True)
class LogConfig:
    """Logging (structlog): events, never one per tick."""

    level: Literal["debug", "info", "warning", "error"] = param("info", doc="Lowest level logged")
    format: Literal["auto", "json", "console"] = param(
        "auto", doc="'auto': JSON lines when stdout is not a terminal (journald), else console"
    )
    status_interval_s: float = param(
        5.0,
        doc="Period of the loop-figures status event in the foreground run (0: never)",
        unit="s",
        ge=0,
    )


@dataclass(frozen=True, slots=True)
class GripperdConfig:
    """The root of the YAML file."""

    finger: FingerParams = section(FingerParams, doc="Physical parameters of each finger (SI)")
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
    hal: HalConfig = section(HalConfig, doc="Hardware abstraction layer")
    log: LogConfig = section(LogConfig, doc="Logging")

    def validate(self) -> list[tuple[str, str]]:
        problems = authority_problems(self) + _fifo_spin_problems(self)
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


def authority_problems(cfg: GripperdConfig) -> list[tuple[str, str]]:
    """DESIGN-NOTES' condition ``|tau_i| / 2 > |xi|`` for the worst reference in the envelope.

    Half a coil torque must cover the elastic load at the envelope's edge, the oil damping
    at full reference speed, the centripetal term and the reference acceleration.
    """
    f = cfg.finger
    inertia = f.inertia_kgm2
    half_coil = 0.5 * f.coil_torque_nm * cfg.control.force_fraction
    alpha_max = math.radians(cfg.reference.max_alpha_deg)
    elastic = f.bending_stiffness_nm_per_rad * alpha_max * math.cos(alpha_max)
    if elastic >= half_coil:
        return [
            (
                "reference.max_alpha_deg",
                f"the bellows' restoring torque at {cfg.reference.max_alpha_deg:g} deg "
                f"({elastic:.4g} N m) exceeds half a coil torque ({half_coil:.4g} N m): "
                f"the finger cannot be held there; lower it to at most "
                f"{math.degrees(f.max_alpha_for_authority_rad() * 0.95):.1f} deg",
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
                f"{cfg.reference.max_accel_rad_s2:g} rad/s^2 exceeds what half a coil torque "
                f"leaves at the envelope edge ({left:.4g} rad/s^2 after elastic "
                f"{elastic:.3g} N m, damping {damping:.3g} N m, centripetal "
                f"{centripetal:.3g} N m); lower it, or reference.max_alpha_deg or "
                f"reference.max_speed_rad_s",
            )
        ]
    return []


def load_config(path: str | Path) -> GripperdConfig:
    """Load and validate a configuration file, or raise ``ConfigError``."""
    return load_file(GripperdConfig, path)


def load_config_text(text: str, source: str = "<string>") -> GripperdConfig:
    """Load and validate configuration text, or raise ``ConfigError``."""
    return load_text(GripperdConfig, text, source)
