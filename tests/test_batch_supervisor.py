"""``gripperd simulate`` runs the daemon's tick and supervisor on the simulated clock.

A scheduled fault of the simulated gripper (``hal.sim.faults``) trips the supervisor in a
batch run at a tick that follows from the schedule alone, and every coil stays off from
that tick on; a batch run and the daemon's own ``Daemon`` around the same tick give the
same trace, tick for tick, with or without a trip.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gripperd import compose
from gripperd.batch.metrics import summarize
from gripperd.batch.simulation import SimResult
from gripperd.compose import batch_parts, run_scenario
from gripperd.config.overrides import with_keys
from gripperd.daemon.recorder import RecordBuffer
from gripperd.daemon.sdnotify import Notifier
from gripperd.daemon.service import Daemon
from gripperd.daemon.shared import SharedRegion
from gripperd.loop.clock import SimulatedClock
from gripperd.loop.fixed_rate import FixedRateLoop
from gripperd.loop.tick import ControlTick
from gripperd.poses import polar_deg
from gripperd.protocol.replies import DaemonState
from gripperd.scenario.driver import ScenarioDriver
from gripperd.scenario.format import Scenario, ScenarioEvent, load_scenario
from gripperd.schema import GripperdConfig
from hal.sim.config import SimFault

ROOT = Path(__file__).resolve().parent.parent
STEP = load_scenario(ROOT / "config" / "scenarios" / "step.yaml")  # 0.6 s, step at 0.1 s
FAULT_AT_S = 0.2001  # on the sim backend's clock: ticks read x period since it opened


def _with_faults(config: GripperdConfig, *faults: SimFault) -> GripperdConfig:
    return with_keys(config, hal={"sim": {"faults": faults}})


def _first_faulty_tick(config: GripperdConfig) -> int:
    """The tick whose read is the first inside the fault's window: tick k reads the
    sim backend's (k + 2)-th sample (the start measurement is the first)."""
    rate = config.control.rate_hz
    k = 0
    while (k + 2) / rate < FAULT_AT_S:
        k += 1
    return k


@pytest.mark.parametrize(
    ("fault", "code", "extra_ticks"),
    [
        (
            SimFault(kind="nan", finger=1, start_s=FAULT_AT_S, duration_s=0.05),
            "measurement_invalid",
            0,
        ),
        (SimFault(kind="hal_fault", code="bus_off", start_s=FAULT_AT_S, duration_s=0.05), "hal", 0),
        # the third stale tick in a row latches (supervisor.stale_ticks: 3)
        (SimFault(kind="stale", start_s=FAULT_AT_S, duration_s=0.05), "measurement_stale", 2),
        (
            SimFault(kind="lvdt_offset", finger=2, start_s=FAULT_AT_S, offset_m=(4e-4, -4e-4, 0.0)),
            "measurement_jump",
            0,
        ),
    ],
)
def test_a_scheduled_fault_trips_the_supervisor_at_its_tick_and_holds_the_coils_off(
    sim_config: GripperdConfig, fault: SimFault, code: str, extra_ticks: int
) -> None:
    config = _with_faults(sim_config, fault)
    result = run_scenario(config, STEP)
    latched = _first_faulty_tick(config) + extra_ticks
    assert result.fault is not None
    assert result.fault.code == code
    assert result.fault.tick == latched
    assert result.fault.t_s == pytest.approx((latched + 1) / config.control.rate_hz)
    assert len(result.t_s) == round(STEP.duration_s * config.control.rate_hz)  # ran to the end
    assert np.count_nonzero(result.coil[latched - 100 : latched]) > 0  # in control before
    # Off from that tick to the end, long after the fault's own window has passed.
    assert not np.any(result.coil[latched:])
    assert summarize(result)["fault"] == result.fault.as_dict()
    # The same schedule and seed: the same tick (the simulated clock is deterministic).
    again = run_scenario(config, STEP)
    assert again.fault == result.fault
    assert np.array_equal(again.coil, result.coil)


def test_no_fault_scheduled_no_trip(sim_config: GripperdConfig) -> None:
    result = run_scenario(sim_config, STEP)
    assert result.fault is None
    assert summarize(result)["fault"] is None
    assert np.count_nonzero(result.coil[-100:]) > 0  # still in control at the end


def test_an_open_loop_pulse_too_long_trips_the_envelope_where_the_trace_crosses_it(
    sim_config: GripperdConfig,
) -> None:
    """Open loop too: the controller still measures, the supervisor checks the envelope
    (reference.max_alpha_deg + envelope_margin_deg = 35 deg) and cuts the scheduled coils."""
    scenario = Scenario(
        duration_s=0.2,
        mode="open_loop",
        initial_pose_deg=((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        events=(
            ScenarioEvent(t_s=0.0, finger=0, coil=1),
            ScenarioEvent(t_s=0.05, finger=0, coil=0),  # coasts to ~70 deg without a supervisor
            ScenarioEvent(t_s=0.0, finger=1, coil=2),  # scheduled to stay on to the end
        ),
    )
    result = run_scenario(sim_config, scenario)
    assert result.fault is not None
    assert result.fault.code == "envelope"
    k = result.fault.tick
    alpha_meas, _ = polar_deg(result.tilt_meas[:, 0])
    envelope = sim_config.reference.max_alpha_deg + sim_config.supervisor.envelope_margin_deg
    assert alpha_meas[k] > envelope >= alpha_meas[:k].max()  # the first tick beyond it
    assert np.all(result.coil[:k, 1] == 2)  # finger 1's open-loop coil, as scheduled ...
    assert not np.any(result.coil[k:])  # ... until the trip


# -- the batch run and the daemon ---------------------------------------------------------------


def _daemon_trace(config: GripperdConfig, scenario: Scenario) -> tuple[np.ndarray, Daemon]:
    """The scenario under ``gripperd run``'s ``Daemon``, around the same components, in the
    fixed-rate loop on a simulated clock; its per-tick trace (``RecordBuffer``)."""
    parts = batch_parts(config, scenario)
    ticks = round(scenario.duration_s * config.control.rate_hz)
    clock = SimulatedClock()
    tick = ControlTick(parts.backend, parts.controller, parts.supervisor, clock.now)
    trace = RecordBuffer(ticks)
    daemon = Daemon(
        compose.daemon_setup(config),
        tick,
        Notifier(None),
        SharedRegion(config.loop.stats_window, 0),
        None,
        driver=ScenarioDriver(scenario, parts.controller),
        trace=trace,
        start_enabled=True,
    )
    loop = FixedRateLoop(config.control.period_s, daemon, clock, strategy="sleep", spin_s=0.0)
    daemon.loop = loop
    with parts.backend:
        tick.start()
        assert daemon.driver is not None
        daemon.driver.start()
        daemon.started()
        loop.run(ticks)
    return trace.values(), daemon


def _assert_same(batch: SimResult, values: np.ndarray) -> None:
    assert len(values) == len(batch.t_s)
    fingers = values[:, 3:].reshape(len(values), 3, 14)  # recorder: 3 per tick, 14 per finger
    assert np.array_equal(fingers[:, :, 0:2], batch.tilt_meas, equal_nan=True)
    assert np.array_equal(fingers[:, :, 2:4], batch.tilt_ref, equal_nan=True)
    assert np.array_equal(fingers[:, :, 6], batch.coil.astype(float))


def test_batch_and_daemon_give_the_same_trace(sim_config: GripperdConfig) -> None:
    batch = run_scenario(sim_config, STEP)
    values, daemon = _daemon_trace(sim_config, STEP)
    _assert_same(batch, values)
    assert daemon.state is DaemonState.ENABLED
    assert np.count_nonzero(batch.coil) > 0


def test_batch_and_daemon_trip_at_the_same_tick(sim_config: GripperdConfig) -> None:
    config = _with_faults(
        sim_config, SimFault(kind="nan", finger=0, start_s=FAULT_AT_S, duration_s=0.01)
    )
    batch = run_scenario(config, STEP)
    values, daemon = _daemon_trace(config, STEP)
    _assert_same(batch, values)
    assert batch.fault is not None
    assert daemon.state is DaemonState.FAULT
    assert str(daemon.tick.supervisor.fault) == batch.fault.code
    enabled = values[:, 2]  # the daemon's state per tick: 1 while enabled
    assert np.flatnonzero(enabled == 0)[0] == batch.fault.tick


# -- the command ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_simulate_reports_a_trip_once_and_exits_1(
    tmp_path: Path, sim_config: GripperdConfig
) -> None:
    config = tmp_path / "faulty.yaml"
    text = (
        (ROOT / "config" / "sim.yaml")
        .read_text()
        .replace(
            "    initial_pose_deg: [[10, 0], [10, 120], [10, 240]]\n",
            "    initial_pose_deg: [[10, 0], [10, 120], [10, 240]]\n"
            f"    faults: [{{kind: nan, finger: 2, start_s: {FAULT_AT_S}, duration_s: 0.05}}]\n",
        )
    )
    assert "faults:" in text
    config.write_text(text)
    out = tmp_path / "out"
    r = subprocess.run(
        [
            *(sys.executable, "-m", "gripperd.commands.main", "simulate"),
            *("--config", str(config), "--scenario", "config/scenarios/step.yaml"),
            *("--out", str(out), "--no-plot", "-q"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
    )
    k = _first_faulty_tick(sim_config)
    assert r.returncode == 1, r.stderr
    assert r.stderr.count("fault: the supervisor latched") == 1
    assert f"latched measurement_invalid at tick {k} " in r.stderr
    assert "finger 2: an LVDT reading is not a number" in r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fault"]["code"] == "measurement_invalid"
    assert summary["fault"]["tick"] == k
    assert (out / "trace.csv").exists()
