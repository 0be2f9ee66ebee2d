"""The latency test's tick: the daemon's ``ControlTick`` on replayed LVDT samples."""

from __future__ import annotations

import math

import pytest

from gripperd.commands.latency_test import ReplayedTick, record_lvdt
from gripperd.loop.replay import ReplayBackend
from gripperd.schema import GripperdConfig
from hal.types import CoilCommand, Measurement


def test_replay_runs_forward_then_backward_without_repeating_an_end() -> None:
    backend = ReplayBackend([[float(i)] * 9 for i in range(4)], period_s=0.001)
    m = Measurement()
    seen = []
    with backend:
        for _ in range(9):
            backend.read(m)
            seen.append((int(m.lvdt_m[0]), m.seq))
        backend.write(CoilCommand())
        assert backend.commands == 1  # dropped, but counted
    assert [x for x, _ in seen] == [0, 1, 2, 3, 2, 1, 0, 1, 2]
    assert [seq for _, seq in seen] == list(range(1, 10))  # every sample is fresh
    assert m.t_s == pytest.approx(9 * 0.001)


def test_the_replayed_tick_runs_the_controller_and_the_supervisor(
    sim_config: GripperdConfig,
) -> None:
    samples = record_lvdt(sim_config, 1000)
    assert len(samples) == 1001  # the start measurement, then one per tick
    replay = ReplayedTick.from_samples(sim_config, samples)
    replay.tick.clock = None  # no wall-clock stall check: this machine is shared
    try:
        replay.time_ticks_us(3000)  # three passes: forward, backward, forward
        assert replay.fault is None  # the turns at both ends look like real motion
        assert replay.backend.commands == 3000  # every tick wrote its command
    finally:
        replay.close()
    samples[500][4] = math.nan  # finger 1's second LVDT
    poisoned = ReplayedTick.from_samples(sim_config, samples)
    poisoned.tick.clock = None
    try:
        poisoned.time_ticks_us(498)
        assert poisoned.fault is None
        poisoned.time_ticks_us(1)  # tick 498 reads sample 499: not yet
        assert poisoned.fault is None
        poisoned.time_ticks_us(1)  # sample 500
        assert poisoned.fault is not None
        assert poisoned.fault.startswith("measurement_invalid: finger 1")
        assert poisoned.tick.written == [0, 0, 0]
    finally:
        poisoned.close()


def test_with_channel_maps_the_samples_are_physical_and_corrected_once(
    sim_config: GripperdConfig,
) -> None:
    """A gripper wired unlike the sim's defaults and configured to match: the samples are
    the backend's physical readings, and the replay corrects them once, as the recorded
    tick did (twice, finger 0's cycled channels would push the wrong way and trip)."""
    import dataclasses  # noqa: PLC0415

    from hal.model.fingers import FingerSetup  # noqa: PLC0415
    from hal.sim.config import SimFinger  # noqa: PLC0415

    built = SimFinger(coil_bellows=(2, 3, 1), lvdt_bellows=(3, 1, 2), lvdt_offset_m=(0, 1e-5, 0))
    sim = dataclasses.replace(sim_config.hal.sim, fingers=(built,))
    setup = FingerSetup(
        coil_channels=(3, 1, 2), lvdt_channels=(2, 3, 1), lvdt_offset_m=(1e-5, 0, 0)
    )
    config = dataclasses.replace(
        sim_config, fingers=(setup,), hal=dataclasses.replace(sim_config.hal, sim=sim)
    )
    samples = record_lvdt(config, 1000)
    assert samples[0][1] != samples[0][0]  # physical: channel 2 carries bellow 1's offset
    replay = ReplayedTick.from_samples(config, samples)
    replay.tick.clock = None
    try:
        replay.time_ticks_us(2000)
        assert replay.fault is None
    finally:
        replay.close()
