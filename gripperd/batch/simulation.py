"""Run a scenario on the simulated gripper as fast as the machine allows, with the daemon's tick.

The run is ``ControlTick`` (read -> control -> supervise -> write, ``gripperd.loop.tick``)
inside ``FixedRateLoop`` on a ``SimulatedClock``, with the daemon's order around it
(schedule check, scenario, tick).  The ``sim`` backend advances its plant one period per
read, so simulated time is exact and a run is deterministic for a seed.  A supervisor
trip holds every coil off to the end, as the daemon's fault state does, and the result
says which fault latched at which tick.  ``gripperd.commands.simulate`` builds the parts.
"""

from __future__ import annotations

import contextlib
import gc
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gripperd.control.finger import FingerController
from gripperd.control.gripper import GripperController
from gripperd.loop.clock import SimulatedClock
from gripperd.loop.fixed_rate import FixedRateLoop
from gripperd.loop.tick import ControlTick
from gripperd.safety.supervisor import Fault, Supervisor
from gripperd.scenario.driver import ScenarioDriver
from gripperd.scenario.format import Scenario
from hal.errors import HalError
from hal.model.channels import ChannelMap
from hal.sim.backend import SimBackend
from hal.types import N_FINGERS, CoilCommand

Array = NDArray[np.float64]

PROGRESS_CALLS = 200
"""How many times ``simulate`` calls its ``progress`` over a run (at most)."""

Recorder = Callable[
    [float, float, bool, Sequence[FingerController], Sequence[int], Sequence[float]], object
]
"""Called once per tick with what the daemon's recording stores (``RecordBuffer.add`` of
``gripperd.daemon.recorder``): deadline, lateness [s], enabled, the fingers' controllers,
the coils written and the LVDT readings [m] the controller saw."""


@dataclass(frozen=True)
class BatchParts:
    """What a batch run is made of: the components of one configuration, not opened."""

    backend: SimBackend  # the plant; its true state is recorded beside the measurement
    controller: GripperController
    supervisor: Supervisor
    rate_hz: float  # the control rate: the backend's plant advances 1 / rate_hz per read
    c_per_s: float  # the sliding surface's slope, for the metrics
    channels: ChannelMap | None = None  # the maps and LVDT calibration of fingers:

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class BatchFault:
    """The fault the supervisor latched: every coil is off from ``tick`` on."""

    code: str  # a ``Fault`` value: ``measurement_invalid``, ``envelope``, ...
    message: str
    tick: int  # the tick (0-based) whose checks latched it
    t_s: float  # that tick's time on the trace's time line

    def as_dict(self) -> dict[str, object]:
        return {"code": self.code, "message": self.message, "tick": self.tick, "t_s": self.t_s}


@dataclass(frozen=True)
class SimResult:
    """Per-tick arrays, shape (ticks, 3 fingers) unless noted; tilt vectors are (..., 2)."""

    t_s: Array  # (ticks,)
    tilt: Array  # true tilt vector of the plant
    tilt_meas: Array  # tilt the controller measured
    tilt_ref: Array  # the controller's reference
    tilt_target: Array  # the commanded target (step or circle point)
    coil: NDArray[np.int8]  # the coils written
    step_times_s: tuple[tuple[float, ...], ...]  # per finger: times of its target changes
    mode: str
    rate_hz: float
    c_per_s: float  # the sliding surface's slope: its zero dynamics decay as exp(-c t)
    wall_s: float
    fault: BatchFault | None = None  # the supervisor's trip, if any

    @property
    def realtime_factor(self) -> float:
        duration = self.t_s[-1] if len(self.t_s) else 0.0
        return float(duration / self.wall_s) if self.wall_s > 0 else math.inf


class BatchTick:
    """The loop's tick: the daemon's per-tick order around ``ControlTick``, and the record.

    As ``Daemon.__call__``: the supervisor checks the schedule, the scenario is applied at
    the controller's time (executed ticks x period) while control is on, then the tick.
    Once the supervisor latches a fault, control is off for good (the daemon's fault
    state, with no operator to reset it): coils off, references at the measured pose.
    Row ``k`` of the record is stamped ``(k + 1) x period`` on the scenario's time line,
    whose zero is the first measurement: the ``sim`` backend's read samples the plant one
    period after the tick's deadline.
    """

    def __init__(
        self,
        parts: BatchParts,
        scenario: Scenario,
        ticks: int,
        progress: Callable[[float], None] | None = None,
        record: Recorder | None = None,
    ) -> None:
        self.backend = parts.backend
        self.supervisor = parts.supervisor
        self.period_s = parts.period_s
        clock = self.clock = SimulatedClock()
        self.tick = ControlTick(
            parts.backend, parts.controller, parts.supervisor, clock.now, parts.channels
        )
        self.driver = ScenarioDriver(scenario, parts.controller)
        if scenario.mode == "open_loop":
            self.tick.open_loop = CoilCommand()  # the scenario's coils, all off until told
        self.loop = FixedRateLoop(self.period_s, self, clock, strategy="sleep", spin_s=0.0)
        self.ticks = ticks
        self.executed = 0
        self.fault: BatchFault | None = None
        self._progress = progress
        self._record = record
        self._every = max(1, -(-ticks // PROGRESS_CALLS)) if progress is not None else ticks + 1
        self.t_s = [0.0] * ticks
        # Per finger, 9 values a tick: true p, measured p, reference p, target p, coil.
        self.rows: list[list[float]] = [[] for _ in range(N_FINGERS)]

    def __call__(self, k: int, deadline_s: float) -> bool:
        tick, sup = self.tick, self.supervisor
        sup.check_schedule(k, self.loop.lateness_s)
        i = self.executed
        t = i * self.period_s
        self.executed = i + 1
        if tick.enabled:
            open_loop = tick.open_loop
            self.driver.apply(t, tick.command if open_loop is None else open_loop)
        tick(k, deadline_s)
        if sup.fault is not None and self.fault is None:
            self._latched(sup.fault, i)
        record = self._record
        if record is not None:
            record(
                deadline_s,
                self.loop.lateness_s,
                tick.enabled,
                tick.controller.fingers,
                tick.written,
                tick.measurement.lvdt_m,
            )
        self.t_s[i] = (i + 1) * self.period_s
        true_state = self.backend.true_state
        target, written = self.driver.target, tick.written
        for f, fc in enumerate(tick.controller.fingers):
            ref, tgt = fc.reference, target[f]
            p1, p2, _, _ = true_state(f)
            self.rows[f] += (p1, p2, fc.p1, fc.p2, ref.p1, ref.p2, tgt[0], tgt[1], written[f])
        if i % self._every == 0 and self._progress is not None:
            self._progress(t)
        return True

    def _latched(self, fault: Fault, i: int) -> None:
        """As the daemon's ``_fault_latched``: coils off, control off, the backend told."""
        tick, sup = self.tick, self.supervisor
        tick.command.all_off()  # the supervisor has written them off already
        tick.enabled = False
        self.fault = BatchFault(str(fault), sup.message, i, (i + 1) * self.period_s)
        with contextlib.suppress(HalError):
            self.backend.report_fault(str(fault), estop=fault is Fault.ESTOP)

    def run(self) -> float:
        """Open the backend, start from its first measurement, run every tick; wall [s].

        The garbage collector is off while the ticks run: they make no reference cycles,
        and its passes over the growing record cost time in proportion to it (a run is
        bounded; the daemon, which runs for days, freezes its start-up objects instead).
        """
        with self.backend:
            self.tick.start()
            self.driver.start()
            collecting = gc.isenabled()
            gc.disable()
            try:
                wall0 = time.perf_counter()
                self.loop.run(self.ticks)
                return time.perf_counter() - wall0
            finally:
                if collecting:
                    gc.enable()


def run_ticks(duration_s: float, rate_hz: float) -> int:
    """The ticks a run of ``duration_s`` takes at ``rate_hz`` (``simulate``'s count)."""
    return round(duration_s / (1.0 / rate_hz))


def simulate(
    parts: BatchParts,
    scenario: Scenario,
    progress: Callable[[float], None] | None = None,
    record: Recorder | None = None,
) -> SimResult:
    """Simulate ``scenario`` closed or open loop; returns the per-tick record.

    ``progress(simulated_s)``, if given, is called now and then (``PROGRESS_CALLS`` times
    over the run) with the simulated time done so far; ``record``, if given, once per tick
    (``Recorder``: what ``gripperd simulate --record`` writes).
    """
    n = run_ticks(scenario.duration_s, parts.rate_hz)
    run = BatchTick(parts, scenario, n, progress, record)
    wall = run.run()
    data = np.stack([np.asarray(r).reshape(n, 9) for r in run.rows], axis=1)  # (n, 3, 9)
    return SimResult(
        t_s=np.asarray(run.t_s),
        tilt=data[:, :, 0:2],
        tilt_meas=data[:, :, 2:4],
        tilt_ref=data[:, :, 4:6],
        tilt_target=data[:, :, 6:8],
        coil=data[:, :, 8].astype(np.int8),
        step_times_s=tuple(tuple(s) for s in run.driver.step_times),
        mode=scenario.mode,
        rate_hz=parts.rate_hz,
        c_per_s=parts.c_per_s,
        wall_s=wall,
        fault=run.fault,
    )
