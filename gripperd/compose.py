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
from typing import TYPE_CHECKING

from gripperd.batch.simulation import BatchParts, Recorder, SimResult, run_ticks, simulate
from gripperd.control.gripper import GripperController
from gripperd.daemon.config import DaemonSetup
from gripperd.safety.supervisor import Supervisor
from hal.backend import Backend, BackendContext
from hal.hot_path import HOT_PATH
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
    )


def backend(config: GripperdConfig) -> Backend:
    """The backend ``hal.backend`` names, with its section (not opened)."""
    name = config.hal.backend
    return create_backend(name, config.hal.section(name), backend_context(config))


def daemon_setup(config: GripperdConfig) -> DaemonSetup:
    """The daemon's own sections, and what it must know of the rest."""
    return DaemonSetup(
        rate_hz=config.control.rate_hz,
        backend_name=config.hal.backend,
        hot_path=HOT_PATH.describe(),
        status_interval_s=config.log.status_interval_s,
        daemon=config.daemon,
        record=config.record,
        control_socket=config.control_socket,
    )


def sim_backend(config: GripperdConfig) -> SimBackend:
    """The simulated gripper of ``hal.sim`` (batch runs, and the node's plant)."""
    from hal.sim.backend import SimBackend  # noqa: PLC0415 - only where a plant is wanted

    return SimBackend.create(config.hal.sim, backend_context(config))


def controller(config: GripperdConfig) -> GripperController:
    """The three fingers' controllers, from the finger, control and estimator sections."""
    return GripperController(
        config.finger, config.control, config.reference, config.estimator, config.input_filter
    )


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
