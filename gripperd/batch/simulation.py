"""Run a scenario on the simulated gripper as fast as the machine allows.

The loop is the daemon's tick (read -> control -> write) without the clock: the ``sim``
backend advances its plant one control period per read, so simulated time is exact and
the run is deterministic for a given seed.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gripperd import compose
from gripperd.scenario.driver import ScenarioDriver
from gripperd.scenario.format import Scenario
from gripperd.schema import GripperdConfig
from hal.sim.backend import SimBackend
from hal.types import N_FINGERS, CoilCommand, Measurement

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SimResult:
    """Per-tick arrays, shape (ticks, 3 fingers) unless noted; tilt vectors are (..., 2)."""

    t_s: Array  # (ticks,)
    tilt: Array  # true tilt vector of the plant
    tilt_meas: Array  # tilt the controller measured
    tilt_ref: Array  # the controller's reference
    tilt_target: Array  # the commanded target (step or circle point)
    coil: NDArray[np.int8]
    step_times_s: tuple[tuple[float, ...], ...]  # per finger: times of its target changes
    mode: str
    rate_hz: float
    c_per_s: float  # the sliding surface's slope: its zero dynamics decay as exp(-c t)
    wall_s: float

    @property
    def realtime_factor(self) -> float:
        duration = self.t_s[-1] if len(self.t_s) else 0.0
        return float(duration / self.wall_s) if self.wall_s > 0 else math.inf


def make_backend(config: GripperdConfig, scenario: Scenario) -> SimBackend:
    """The sim backend of ``config``, started at the scenario's initial pose if it has one."""
    if scenario.initial_pose_deg is not None:
        sim = dataclasses.replace(config.hal.sim, initial_pose_deg=scenario.initial_pose_deg)
        config = dataclasses.replace(config, hal=dataclasses.replace(config.hal, sim=sim))
    return compose.sim_backend(config)


PROGRESS_CALLS = 200
"""How many times ``run_scenario`` calls its ``progress`` over a run (at most)."""


def run_scenario(
    config: GripperdConfig,
    scenario: Scenario,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Simulate ``scenario`` closed or open loop; returns the per-tick record.

    ``progress(simulated_s)``, if given, is called now and then (``PROGRESS_CALLS`` times
    over the run) with the simulated time done so far.
    """
    dt = config.control.period_s
    n = round(scenario.duration_s / dt)
    every = max(1, -(-n // PROGRESS_CALLS)) if progress is not None else n + 1
    backend = make_backend(config, scenario)
    controller = compose.controller(config)
    closed = scenario.mode == "closed_loop"
    m = Measurement()
    cmd = CoilCommand()
    targets = ScenarioDriver(scenario, controller)
    rec_t = [0.0] * n
    rec: list[list[float]] = [[] for _ in range(N_FINGERS)]  # 9 values per tick, see below
    fingers = controller.fingers
    true_state = backend.true_state
    coils = cmd.coil
    with backend:
        backend.read(m)
        controller.reset(m)
        targets.start()
        wall0 = time.perf_counter()
        for k in range(n):
            t = k * dt
            targets.apply(t, cmd)
            if closed:
                controller.step(m, cmd)
            backend.write(cmd)
            rec_t[k] = m.t_s
            for f in range(N_FINGERS):
                fc = fingers[f]
                ref = fc.reference
                tgt = targets.target[f]
                p1, p2, _, _ = true_state(f)
                # true p, measured p, reference p, target p, coil
                rec[f] += (p1, p2, fc.p1, fc.p2, ref.p1, ref.p2, tgt[0], tgt[1], coils[f])
            backend.read(m)
            if k % every == 0 and progress is not None:
                progress(k * dt)
        wall = time.perf_counter() - wall0
    data = np.stack([np.asarray(r).reshape(n, 9) for r in rec], axis=1)  # (n, 3, 9)
    return SimResult(
        t_s=np.asarray(rec_t),
        tilt=data[:, :, 0:2],
        tilt_meas=data[:, :, 2:4],
        tilt_ref=data[:, :, 4:6],
        tilt_target=data[:, :, 6:8],
        coil=data[:, :, 8].astype(np.int8),
        step_times_s=tuple(tuple(s) for s in targets.step_times),
        mode=scenario.mode,
        rate_hz=config.control.rate_hz,
        c_per_s=config.control.c_per_s,
        wall_s=wall,
    )
