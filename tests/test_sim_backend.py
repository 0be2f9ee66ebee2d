"""The ``sim`` backend through the HAL seam (``hal.backend.Backend``)."""

from __future__ import annotations

import contextlib
import dataclasses
import math
import warnings

import numpy as np
import pytest

from gripperd import compose
from hal.backend import Backend
from hal.errors import HalError, HalFaultError
from hal.model.kinematics import tilt_from_polar
from hal.model.lvdt import bellows_from_tilt_exact
from hal.model.params import FingerParams
from hal.registry import backend_class
from hal.sim.backend import SimBackend
from hal.sim.config import SimConfig, SimFault
from hal.types import CoilCommand, Measurement
from tests.hal_support import coil_command

PARAMS = FingerParams()
RATE_HZ = 2000.0


def make(**sim: object) -> SimBackend:
    return SimBackend(PARAMS, RATE_HZ, SimConfig(**sim))  # type: ignore[arg-type]


def test_registered_as_sim() -> None:
    assert backend_class("sim") is SimBackend
    assert SimBackend.name == "sim"
    assert issubclass(SimBackend, Backend)


def test_created_from_its_section_and_the_context() -> None:
    schema = pytest.importorskip("gripperd.schema")
    cfg = schema.GripperdConfig()
    sim = dataclasses.replace(cfg.hal.sim, dead_time_ticks=3, seed=9)
    cfg = dataclasses.replace(cfg, hal=dataclasses.replace(cfg.hal, sim=sim))
    backend = compose.sim_backend(cfg)
    assert backend.period_s == pytest.approx(1.0 / cfg.control.rate_hz)
    assert backend.read_timeout_s == cfg.hal.read_timeout_s
    assert backend.actuators.dead_time_ticks == 3
    assert backend.finger is cfg.finger


def test_read_and_write_need_an_open_backend() -> None:
    backend = make()
    m = Measurement()
    with pytest.raises(HalError, match="not open"):
        backend.read(m)
    with pytest.raises(HalError, match="not open"):
        backend.write(CoilCommand())


def test_open_read_write_close() -> None:
    backend = make(dead_time_ticks=0)
    m = Measurement()
    backend.open()
    assert backend.is_open
    backend.open()  # opening an open backend does nothing
    for k in range(1, 11):
        backend.write(coil_command(1, 2, 3))
        backend.read(m)
        assert m.seq == k
        assert m.t_s == pytest.approx(k / RATE_HZ, abs=1e-15)
        assert backend.time_s == m.t_s
    assert all(abs(backend.true_state(f)[2]) + abs(backend.true_state(f)[3]) > 0 for f in range(3))
    backend.close()
    assert not backend.is_open
    backend.close()  # idempotent


def test_close_commands_every_coil_off() -> None:
    backend = make()
    backend.open()
    backend.write(coil_command(1, 2, 3))
    backend.close()
    assert backend.actuators.held[:3] == (0, 0, 0)


def test_context_manager_and_no_leak_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResourceWarning)
        with make() as backend:
            assert backend.is_open
            backend.read(Measurement())
        assert not backend.is_open
        del backend


def test_reading_fills_nine_values_from_the_true_state() -> None:
    poses = ((12.0, 40.0), (0.0, 0.0), (25.0, -100.0))
    backend = make(initial_pose_deg=poses, lvdt_quantization=False)
    m = Measurement()
    with backend:
        backend.read(m)
        for _ in range(20):  # move, then read again
            backend.write(coil_command(2, 1, 3))
            backend.read(m)
        for f in range(3):
            p1, p2, _, _ = backend.true_state(f)
            z = bellows_from_tilt_exact(PARAMS.lever_arm_m, PARAMS.joint_offset_m, p1, p2)
            np.testing.assert_allclose(
                m.lvdt_m[3 * f : 3 * f + 3], PARAMS.area_ratio * np.array(z), atol=1e-17
            )


def test_quantised_reading_is_within_half_a_count() -> None:
    backend = make(initial_pose_deg=((12.0, 40.0), (5.0, 0.0), (25.0, -100.0)))
    m = Measurement()
    with backend:
        backend.read(m)
        for f in range(3):
            p1, p2, _, _ = backend.true_state(f)
            z = bellows_from_tilt_exact(PARAMS.lever_arm_m, PARAMS.joint_offset_m, p1, p2)
            for i in range(3):
                exact = PARAMS.area_ratio * z[i]
                assert abs(m.lvdt_m[3 * f + i] - exact) <= 0.5 / PARAMS.lvdt_counts_per_m


def test_initial_pose_and_reset_on_open() -> None:
    backend = make(initial_pose_deg=((10.0, 90.0), (0.0, 0.0), (0.0, 0.0)), dead_time_ticks=0)
    p = tilt_from_polar(math.radians(10.0), math.radians(90.0))
    assert backend.true_state(0) == pytest.approx((*p, 0.0, 0.0), abs=1e-15)
    m = Measurement()
    with backend:
        backend.write(coil_command(1, 0, 0))
        for _ in range(10):
            backend.read(m)
    assert backend.true_state(0) != pytest.approx((*p, 0.0, 0.0), abs=1e-6)
    with backend:  # a fresh experiment
        assert backend.time_s == 0.0
        assert backend.true_state(0) == pytest.approx((*p, 0.0, 0.0), abs=1e-15)


def test_runs_are_deterministic_for_a_seed() -> None:
    def run(seed: int) -> list[list[float]]:
        backend = make(
            seed=seed, lvdt_noise_m=1e-6, coil_gain_error_max=0.3, disturbance_amplitude_m=5e-7
        )
        m = Measurement()
        rows = []
        with backend:
            for k in range(50):
                backend.write(coil_command(k % 4, (k + 1) % 4, (k + 2) % 4))
                backend.read(m)
                rows.append(list(m.lvdt_m))
        return rows

    assert run(1) == run(1)
    assert run(1) != run(2)


def test_open_loop_scenario_moves_the_finger_along_its_torque() -> None:
    """Commands set per tick by a scenario: coil 1 (torque +x) for 20 ms, then nothing."""
    backend = make(dead_time_ticks=1)
    m = Measurement()
    p1_trace = []
    with backend:
        for k in range(400):
            backend.write(coil_command(1 if k < 40 else 0, 0, 0))
            backend.read(m)
            p1_trace.append(backend.true_state(0)[0])
        assert backend.true_state(1) == (0.0, 0.0, 0.0, 0.0)
    assert p1_trace[0] == 0.0  # one tick of dead time: the first period is unforced
    assert p1_trace[1] > 0.0
    assert max(p1_trace) > 0.05
    assert p1_trace[-1] < 0.5 * max(p1_trace)  # the bellows pull it back


def test_invalid_command_is_refused() -> None:
    with make() as backend, pytest.raises(ValueError, match="out of range"):
        backend.write(coil_command(5, 0, 0))


def test_a_finger_driven_off_the_hemisphere_is_a_fault() -> None:
    """Full force on one coil for long: the bellows cannot hold it (k alpha < d F up to
    90 deg), so the finger leaves the hemisphere and the plant reports a fault."""
    backend = make()
    m = Measurement()

    def drive() -> None:
        for _ in range(4000):
            backend.write(coil_command(1, 0, 0))
            backend.read(m)

    with backend, pytest.raises(HalFaultError) as info:
        drive()
    assert info.value.code == "sim_diverged"


def test_invalid_configuration_is_refused() -> None:
    with pytest.raises(ValueError, match="initial_pose_deg"):
        make(initial_pose_deg=((95.0, 0.0), (0.0, 0.0), (0.0, 0.0)))
    with pytest.raises(ValueError, match="coil_gain_errors"):
        make(coil_gain_errors=((1.0, 1.0, 0.0), (1.0, 1.0, 1.0), (1.0, 1.0, 1.0)))
    with pytest.raises(ValueError, match="rate"):
        SimBackend(PARAMS, 0.0)


def test_explicit_gain_factors() -> None:
    gains = ((1.2, 1.0, 1.0), (1.0, 0.8, 1.0), (1.0, 1.0, 1.1))
    backend = make(coil_gain_errors=gains, coil_gain_error_max=0.3)
    assert backend.actuators.gains == gains


def test_diagnostics_show_the_scheduled_faults_active_now() -> None:
    faults = (
        SimFault(kind="nan", finger=1, start_s=0.005, duration_s=0.005),
        SimFault(kind="hal_fault", code="node_leak", start_s=0.0075, duration_s=1.0),
    )
    backend = make(faults=faults)
    m = Measurement()
    seen = []
    with backend:
        for _ in range(round(0.012 * RATE_HZ)):
            with contextlib.suppress(HalFaultError):
                backend.read(m)
            d = backend.diagnostics()
            assert d["time_s"] == pytest.approx(backend.time_s)
            assert d["faults_scheduled"] == 2
            seen.append((d["faults_active"], d["active_faults"]))
    assert seen[0] == (0, "")  # t = 0.5 ms
    assert seen[round(0.006 * RATE_HZ) - 1] == (1, "faults[0] nan finger 1")
    assert seen[round(0.008 * RATE_HZ) - 1] == (
        2,
        "faults[0] nan finger 1, faults[1] hal_fault node_leak",
    )
    assert seen[-1] == (1, "faults[1] hal_fault node_leak")  # the nan is over at 10 ms


def test_the_default_diagnostics_are_empty() -> None:
    assert Backend.diagnostics(make()) == {}  # the base class's, for a backend without any
