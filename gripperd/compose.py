"""Components from the whole configuration: the one place that knows every section.

Each component takes its own section(s), never the root (docs/architecture.md): a backend
its ``hal.<name>`` section and a ``BackendContext``, the controller its sections, the
supervisor its limits and its envelope, the node its plant and its link.  This module
hands them out.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from gripperd.batch.simulation import BatchParts, Recorder, SimResult, run_ticks, simulate
from gripperd.calibration import file as calfile
from gripperd.calibration.file import CalibrationFile
from gripperd.calibration.store import CalibrationStore
from gripperd.control.gripper import GripperController
from gripperd.daemon.config import DaemonSetup
from gripperd.errors import ConfigError, ConfigProblem
from gripperd.safety.supervisor import Supervisor
from hal.backend import Backend, BackendContext
from hal.hot_path import HOT_PATH
from hal.model.channels import ChannelMap, channel_map
from hal.registry import create_backend

if TYPE_CHECKING:
    import can

    from gripperd.scenario.format import Scenario
    from gripperd.schema import GripperdConfig
    from hal.node.node import GripperNode
    from hal.sim.backend import SimBackend

#: The envelope check never goes beyond this tilt [deg] (the bellows' workspace).
MAX_ENVELOPE_DEG = 85.0


def backend_context(config: GripperdConfig) -> BackendContext:
    """What every backend is told besides its own section."""
    return BackendContext(
        rate_hz=config.control.rate_hz,
        finger=config.finger,
        read_timeout_s=config.hal.read_timeout_s,
        fingers=config.finger_params,
    )


def backend(config: GripperdConfig) -> Backend:
    """The backend ``hal.backend`` names, with its section (not opened)."""
    name = config.hal.backend
    return create_backend(name, config.hal.section(name), backend_context(config))


def calibrated(
    config: GripperdConfig, config_sha256: str = ""
) -> tuple[GripperdConfig, CalibrationStore]:
    """``config`` with its calibration file (``calibration:``) over ``fingers:``, and the
    store the daemon writes new steps through; ``ConfigError`` naming the file when it
    is bad or was measured on another layout."""
    setting = config.calibration
    path = setting.path(config.record.directory)
    layout = calfile.layout_of(config.control.rate_hz, config.hal.backend, config.setups)
    cal = calfile.read(path) if setting.load else None
    base = config
    if cal is not None:
        calfile.check_layout(cal, path, layout)
        config = _over(base, cal, path)

    def check(new: CalibrationFile) -> list[tuple[str, str]]:
        try:
            _over(base, new, path)
        except ConfigError as exc:
            return [(p.key_path, p.message) for p in exc.problems]
        return []

    store = CalibrationStore(
        path=path,
        in_force=cal,
        layout=layout,
        config_sha256=config_sha256,
        check=check,
        max_pulse_level=setting.max_pulse_level,
        max_pulse_s=setting.max_pulse_s,
        effective=tuple({k: list(getattr(s, k)) for k in calfile.IN_FORCE} for s in config.setups),
    )
    return config, store


def _over(config: GripperdConfig, cal: CalibrationFile, path: Path) -> GripperdConfig:
    """``config`` with ``cal``'s measurements, checked as the loader checks a file."""
    new = dataclasses.replace(config, fingers=cal.over(config.setups))
    problems = [
        (f"fingers[{f}].{key}", text)
        for f, s in enumerate(new.setups)
        for key, text in s.validate()
    ] + new.validate()
    if problems:
        raise ConfigError([ConfigProblem(str(path), None, key, text) for key, text in problems])
    return new


def daemon_setup(
    config: GripperdConfig, calibration: CalibrationStore | None = None
) -> DaemonSetup:
    """The daemon's own sections, and what it must know of the rest."""
    return DaemonSetup(
        rate_hz=config.control.rate_hz,
        backend_name=config.hal.backend,
        hot_path=HOT_PATH.describe(),
        status_interval_s=config.log.status_interval_s,
        daemon=config.daemon,
        record=config.record,
        control_socket=config.control_socket,
        calibration=calibration,
    )


def sim_backend(config: GripperdConfig) -> SimBackend:
    """The simulated gripper of ``hal.sim`` (batch runs, and the node's plant)."""
    from hal.sim.backend import SimBackend  # noqa: PLC0415 - only where a plant is wanted

    return SimBackend.create(config.hal.sim, backend_context(config))


def controller(config: GripperdConfig) -> GripperController:
    """The three fingers' controllers, from the finger, control and estimator sections,
    with the coil gains of ``fingers:``."""
    return GripperController(
        config.finger,
        config.control,
        config.reference,
        config.estimator,
        config.input_filter,
        coil_gains=[s.coil_gains for s in config.setups],
    )


def channels(config: GripperdConfig) -> ChannelMap | None:
    """The channel maps and LVDT calibration of ``fingers:`` (None: nothing to map)."""
    return channel_map(config.setups)


def supervisor(config: GripperdConfig) -> Supervisor:
    """The supervisor of ``supervisor``: its envelope is the reference's plus the margin."""
    envelope_deg = config.reference.max_alpha_deg + config.supervisor.envelope_margin_deg
    envelope_rad = math.radians(min(envelope_deg, MAX_ENVELOPE_DEG))
    return Supervisor(config.supervisor, config.control.period_s, envelope_rad, config.finger)


def node(config: GripperdConfig, send: Callable[[can.Message], None]) -> GripperNode:
    """The software gripper node: the plant of ``hal.sim``, the link of ``hal.can``."""
    from hal.node.node import GripperNode  # noqa: PLC0415 - python-can: the node's command only

    return GripperNode(
        sim_backend(config), config.hal.can, send, summary_interval_s=config.log.status_interval_s
    )


def batch_parts(config: GripperdConfig, scenario: Scenario) -> BatchParts:
    """The components of ``config`` for a batch run: the sim backend (at the scenario's
    initial pose if it has one), the controller and the daemon's supervisor."""
    if scenario.initial_pose_deg is not None:
        sim = dataclasses.replace(config.hal.sim, initial_pose_deg=scenario.initial_pose_deg)
        config = dataclasses.replace(config, hal=dataclasses.replace(config.hal, sim=sim))
    return BatchParts(
        backend=sim_backend(config),
        controller=controller(config),
        supervisor=supervisor(config),
        channels=channels(config),
        rate_hz=config.control.rate_hz,
        c_per_s=config.control.c_per_s,
    )


def run_scenario(
    config: GripperdConfig,
    scenario: Scenario,
    progress: Callable[[float], None] | None = None,
    record: Recorder | None = None,
) -> SimResult:
    """Simulate ``scenario`` on the simulated gripper of ``config`` (see ``simulate``)."""
    return simulate(batch_parts(config, scenario), scenario, progress, record)


def scenario_ticks(config: GripperdConfig, scenario: Scenario) -> int:
    """The ticks ``run_scenario`` takes for ``scenario``."""
    return run_ticks(scenario.duration_s, config.control.rate_hz)
