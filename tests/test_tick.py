"""The control tick with its supervisor, against a backend that fails on cue (the HAL seam)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from gripperd import compose
from gripperd.loop.tick import ControlTick
from gripperd.safety.supervisor import Fault, Supervisor
from gripperd.scenario.driver import ScenarioDriver
from gripperd.scenario.format import load_scenario
from gripperd.schema import GripperdConfig
from hal.errors import HalFault, HalFaultError, HalTimeoutError
from hal.sim.backend import SimBackend
from hal.types import CoilCommand, Measurement

ROOT = Path(__file__).resolve().parents[1]


class FlakyBackend(SimBackend):
    """The simulated gripper, whose reads fail as a test says; it records every command."""

    def __init__(self, config: GripperdConfig) -> None:
        super().__init__(config.finger, config.control.rate_hz, config.hal.sim)
        self.fail: Exception | None = None
        self.sent: list[list[int]] = []

    def _read(self, out: Measurement, timeout_s: float) -> bool:
        if isinstance(self.fail, HalTimeoutError):
            return False
        if self.fail is not None:
            raise self.fail
        return super()._read(out, timeout_s)

    def _write(self, command: CoilCommand) -> None:
        self.sent.append(list(command.coil))
        super()._write(command)


def _tick(config: GripperdConfig) -> tuple[ControlTick, FlakyBackend, Supervisor]:
    backend = FlakyBackend(config)
    sup = Supervisor(
        dataclasses.replace(config.supervisor, stale_ticks=3), config.control.period_s, 0.7
    )
    tick = ControlTick(backend, compose.controller(config), sup)
    return tick, backend, sup


def test_timeouts_are_stale_ticks_then_a_latched_fault_with_coils_off(
    sim_config: GripperdConfig,
) -> None:
    tick, backend, sup = _tick(sim_config)
    with backend:
        tick.start()
        tick.controller.set_target_deg(0, 20.0, 60.0)
        for k in range(20):
            assert tick(k, 0.0)
        assert any(any(c) for c in backend.sent)  # coils fire while healthy
        backend.fail = HalTimeoutError("no answer")
        backend.sent.clear()
        for k in range(2):
            tick(20 + k, 0.0)
        assert not sup.faulted  # two stale ticks: not yet
        tick(22, 0.0)
        assert sup.fault is Fault.MEASUREMENT_STALE
        backend.fail = None  # the link comes back: the fault stays latched, coils stay off
        for k in range(10):
            tick(23 + k, 0.0)
        assert all(c == [0, 0, 0] for c in backend.sent)
        assert sup.faulted


def test_a_hal_fault_trips_and_the_loop_goes_on_with_coils_off(sim_config: GripperdConfig) -> None:
    tick, backend, sup = _tick(sim_config)
    with backend:
        tick.start()
        tick.controller.set_target_deg(1, 20.0, 0.0)
        for k in range(10):
            tick(k, 0.0)
        backend.fail = HalFaultError(HalFault.BUS_OFF, "the controller went bus-off")
        backend.sent.clear()
        for k in range(5):
            assert tick(10 + k, 0.0)
        assert sup.fault is Fault.HAL
        assert sup.message.startswith("bus_off")
        assert backend.sent == [[0, 0, 0]] * 5
        assert not sup.reset()  # the cause is held while reads fail
        backend.fail = None
        backend.sent.clear()
        tick(15, 0.0)  # a successful read: the HAL's cause is gone, the latch stays
        assert sup.faulted
        assert backend.sent == [[0, 0, 0]]
        assert sup.reset()


def test_an_estop_from_the_backend_is_an_estop_fault(sim_config: GripperdConfig) -> None:
    tick, backend, sup = _tick(sim_config)
    with backend:
        tick.start()
        backend.fail = HalFaultError(
            HalFault.NODE_ESTOP_LOCAL, "the node is in ESTOP (ESTOP_LOCAL)"
        )
        tick(0, 0.0)
        assert sup.fault is Fault.ESTOP


def test_disabled_reads_and_estimates_but_fires_no_coil(sim_config: GripperdConfig) -> None:
    tick, backend, _sup = _tick(sim_config)
    with backend:
        tick.start()
        tick.controller.set_target_deg(0, 20.0, 60.0)
        tick.enabled = False
        for k in range(50):
            tick(k, 0.0)
        assert backend.sent == [[0, 0, 0]] * 50
        assert tick.controller.fingers[0].coil != 0  # the controller itself would fire
        tick.enabled = True
        tick(50, 0.0)
        assert backend.sent[-1] != [0, 0, 0]


class WriteFailsBackend(FlakyBackend):
    """Reads work; the command write fails as a test says (a link that goes down mid-tick)."""

    def __init__(self, config: GripperdConfig) -> None:
        super().__init__(config)
        self.write_fails = 0  # how many writes fail from now on

    def _write(self, command: CoilCommand) -> None:
        if self.write_fails:
            self.write_fails -= 1
            raise HalFaultError(
                HalFault.BUS_ERROR, "CAN bus failed to send frame 0x020: Network is down"
            )
        super()._write(command)


def test_a_failed_command_write_latches_a_hal_fault_and_the_loop_goes_on(
    sim_config: GripperdConfig,
) -> None:
    backend = WriteFailsBackend(sim_config)
    sup = Supervisor(sim_config.supervisor, sim_config.control.period_s, 0.7)
    tick = ControlTick(backend, compose.controller(sim_config), sup)
    with backend:
        tick.start()
        tick.controller.set_target_deg(0, 20.0, 60.0)
        for k in range(10):
            tick(k, 0.0)
        backend.write_fails = 2  # this write and the coils-off retry both fail
        assert tick(10, 0.0)  # no exception leaves the tick: the loop goes on
        assert sup.fault is Fault.HAL
        assert "bus_error" in sup.message
        assert tick.written == [0, 0, 0]
        backend.sent.clear()
        for k in range(11, 20):  # the link is back: latched, every command all off
            assert tick(k, 0.0)
        assert backend.sent
        assert all(c == [0, 0, 0] for c in backend.sent)
        assert sup.reset()  # reads succeed again: the HAL cause is gone


@pytest.mark.slow
@pytest.mark.parametrize("rate_hz", [500.0, 1000.0, 2000.0])
@pytest.mark.parametrize("scenario", ["step", "circle", "centre"])
def test_the_sensor_checks_raise_no_false_alarm_in_closed_loop(
    sim_config: GripperdConfig, rate_hz: float, scenario: str
) -> None:
    """The jump and common-mode checks against a plant with noise, coil gain errors,
    mains pickup and the actuator lag, through the shipped scenarios (a regression check
    that their bounds leave room for real motion)."""
    sim = dataclasses.replace(
        sim_config.hal.sim,
        seed=3,
        coil_gain_error_max=0.3,
        lvdt_noise_m=2e-6,
        disturbance_amplitude_m=20e-6,
    )
    config = dataclasses.replace(
        sim_config,
        control=dataclasses.replace(sim_config.control, rate_hz=rate_hz),
        hal=dataclasses.replace(sim_config.hal, sim=sim),
    )
    backend = SimBackend(config.finger, rate_hz, config.hal.sim)
    controller = compose.controller(config)
    sup = compose.supervisor(config)
    tick = ControlTick(backend, controller, sup)
    plan = load_scenario(ROOT / "config" / "scenarios" / f"{scenario}.yaml")
    driver = ScenarioDriver(plan, controller)
    with backend:
        tick.start()
        driver.start()
        for k in range(round(plan.duration_s * rate_hz)):
            sup.check_schedule(k, 0.0)
            driver.apply(k / rate_hz, tick.command)
            tick(k, 0.0)
            assert sup.fault is None, sup.message


class FreezingBackend(FlakyBackend):
    """Reads that take ``freeze_s`` of the clock's time (the process stopped mid-tick)."""

    def __init__(self, config: GripperdConfig, clock: list[float]) -> None:
        super().__init__(config)
        self.clock = clock
        self.freeze_s = 0.0

    def _read(self, out: Measurement, timeout_s: float) -> bool:
        self.clock[0] += self.freeze_s
        return super()._read(out, timeout_s)


def test_a_freeze_between_read_and_write_sends_no_stale_command(
    sim_config: GripperdConfig,
) -> None:
    """Issue 10 (review): lateness is measured when a tick starts; a loop frozen inside the
    tick would have written the command it computed before the freeze."""
    now = [100.0]
    backend = FreezingBackend(sim_config, now)
    sup = Supervisor(sim_config.supervisor, sim_config.control.period_s, 0.7)
    tick = ControlTick(backend, compose.controller(sim_config), sup, lambda: now[0])
    with backend:
        tick.start()
        tick.controller.set_target_deg(0, 20.0, 60.0)
        for k in range(40):
            tick(k, now[0])  # every tick starts on its deadline
            now[0] += sim_config.control.period_s
        assert any(any(c) for c in backend.sent)  # coils firing
        backend.sent.clear()
        backend.freeze_s = 2.0  # stopped for 2 s after its deadline, inside the read
        tick(40, now[0])
        assert sup.fault is Fault.STALL
        assert "within a tick" in sup.message
        assert backend.sent == [[0, 0, 0]]  # what went out after the freeze: coils off
