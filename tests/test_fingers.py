"""Per-finger configuration (``fingers:``): overrides, channel maps, LVDT calibration and
coil-gain compensation, each against what the documentation says it does."""

from __future__ import annotations

import math

import pytest

from gripperd import compose
from gripperd.control.gripper import coil_levels
from gripperd.errors import ConfigError
from gripperd.loop.tick import ControlTick
from gripperd.schema import load_config_text
from hal.errors import HalTimeoutError
from hal.model.channels import ChannelMap, channel_map
from hal.model.fingers import FingerSetup
from hal.sim.backend import SimBackend
from hal.types import CoilCommand, Measurement

BASE = "hal:\n  backend: sim\n"


def test_channel_map_applies_map_sign_gain_and_offset_per_bellow() -> None:
    setups = (
        FingerSetup(lvdt_channels=(2, 3, 1), lvdt_signs=(1, -1, 1)),
        FingerSetup(lvdt_gain=(1.0, 2.0, 0.5), lvdt_offset_m=(1e-5, 0.0, -3e-5)),
        FingerSetup(),
    )
    m, out = Measurement(), Measurement()
    raw = [1e-3 * (i + 1) for i in range(9)]
    m.lvdt_m[:] = raw
    m.t_s, m.seq = 1.25, 7
    ChannelMap(setups).correct(m, out)
    lvdt = out.lvdt_m
    assert (out.t_s, out.seq) == (1.25, 7)
    assert m.lvdt_m == raw  # the physical readings are left as read
    expected = [
        raw[1],  # bellow 1 is physical channel 2
        -raw[2],  # bellow 2 is channel 3, reversed
        raw[0],
        raw[3] - 1e-5,
        2.0 * raw[4],
        0.5 * raw[5] + 3e-5,
        *raw[6:],
    ]
    assert lvdt == pytest.approx(expected, rel=0, abs=1e-15)


def test_channel_map_sends_each_bellow_to_its_coil_channel() -> None:
    cmap = ChannelMap((FingerSetup(coil_channels=(3, 1, 2)), FingerSetup(), FingerSetup()))
    cmd, out = CoilCommand(), CoilCommand()
    for bellow, channel in ((0, 0), (1, 3), (2, 1), (3, 2)):
        cmd.coil[:] = [bellow, bellow, 0]
        cmd.force_fraction[:] = [0.25, 0.5, 0.75]
        cmap.to_physical(cmd, out)
        assert out.coil == [channel, bellow, 0]
        assert out.force_fraction == [0.25, 0.5, 0.75]


def test_no_map_when_every_finger_passes_through() -> None:
    assert channel_map((FingerSetup(),) * 3) is None
    assert channel_map((FingerSetup(), FingerSetup(lvdt_signs=(1, 1, -1)), FingerSetup()))


def test_overrides_reach_each_finger_and_the_sim() -> None:
    cfg = load_config_text(
        BASE + "fingers:\n  - {}\n  - {bending_stiffness_nm_per_rad: 0.12, mass_kg: 0.14}\n"
    )
    p0, p1, p2 = cfg.finger_params
    assert p0 == cfg.finger == p2
    assert (p1.bending_stiffness_nm_per_rad, p1.mass_kg) == (0.12, 0.14)
    assert p1.lever_arm_m == cfg.finger.lever_arm_m
    assert compose.backend_context(cfg).finger_params(1) == p1


@pytest.mark.parametrize(
    ("entry", "needle"),
    [
        ("{coil_channels: [1, 1, 3]}", "fingers[0].coil_channels: must name each channel"),
        ("{lvdt_channels: [1, 2, 4]}", "fingers[0].lvdt_channels"),
        ("{lvdt_signs: [1, 0, 1]}", "fingers[0].lvdt_signs: each must be 1 or -1"),
        ("{lvdt_offset_m: [0.01, 0, 0]}", "fingers[0].lvdt_offset_m"),
        ("{coil_gains: [0.1, 1, 1]}", "fingers[0].coil_gains"),
        ("{lever_arm_m: 0.02}", "lever_arm_m"),
    ],
)
def test_bad_entries_are_refused_by_name(entry: str, needle: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config_text(BASE + f"fingers:\n  - {entry}\n")
    assert needle in str(info.value)


def test_more_than_three_fingers_is_refused() -> None:
    with pytest.raises(ConfigError, match="at most 3 entries"):
        load_config_text(BASE + "fingers: [{}, {}, {}, {}]\n")


@pytest.mark.parametrize(
    ("force_fraction", "gains", "torque"),
    [
        (0.9, (1.3, 0.7, 1.0), 0.7),  # the 0.7 coil cannot reach 0.9: its full torque
        (1.0, (1.0, 1.0, 1.0), 1.0),
        (0.9, (0.8, 1.2, 1.1), 0.8),
        (0.6, (1.3, 0.7, 1.0), 0.6),  # headroom: every coil at the torque asked
    ],
)
def test_compensated_levels_equalise_the_torques(
    force_fraction: float, gains: tuple[float, float, float], torque: float
) -> None:
    levels = coil_levels(force_fraction, (gains,) * 3)
    for f in range(3):
        torques = [levels[4 * f + b + 1] * gains[b] for b in range(3)]
        assert torques == pytest.approx([torque] * 3, rel=1e-12)
        assert max(levels[4 * f + 1 : 4 * f + 4]) <= 1.0


def test_the_controller_fires_the_compensated_level() -> None:
    cfg = load_config_text(
        BASE + "reference: {max_accel_rad_s2: 20}\nfingers:\n  - {coil_gains: [1.3, 0.7, 1.0]}\n"
    )
    ctrl = compose.controller(cfg)
    sim = compose.sim_backend(cfg)
    sim.open()

    m, cmd = Measurement(), CoilCommand()
    sim.read(m)
    ctrl.reset(m)
    seen = {}
    for k in range(400):  # a step of finger 0 fires each of its coils along the way
        if k == 0:
            ctrl.set_target_deg(0, 15.0, 200.0)
        if k == 200:
            ctrl.set_target_deg(0, 15.0, 20.0)
        sim.read(m)
        ctrl.step(m, cmd)
        sim.write(cmd)
        if cmd.coil[0]:
            seen[cmd.coil[0]] = cmd.force_fraction[0]
    assert seen.keys() == {1, 2, 3}
    assert [seen[b] * g for b, g in zip((1, 2, 3), (1.3, 0.7, 1.0), strict=True)] == (
        pytest.approx([0.7] * 3, rel=1e-12)
    )
    off = load_config_text(BASE + "control: {coil_compensation: false}\n" + "fingers:\n  - {}\n")
    assert coil_levels(off.control.force_fraction, None)[1:4] == [1.0, 1.0, 1.0]


def test_authority_is_checked_against_each_fingers_weakest_coil() -> None:
    """The reaching condition's analytic limit on the reference acceleration, with half of
    the weakest coil's torque: accepted just below it, refused just above, naming finger 2."""
    f, weakest = load_config_text(BASE).finger, 0.65
    alpha, v = math.radians(30.0), 4.0
    inertia = f.inertia_kgm2
    left = (
        0.5 * f.coil_torque_nm * weakest
        - f.bending_stiffness_nm_per_rad * alpha * math.cos(alpha)
        - f.damping_nms_per_rad * v
        - inertia * math.sin(alpha) * v * v
    ) / inertia
    entries = "fingers:\n  - {}\n  - {}\n  - {coil_gains: [1.0, 0.65, 1.2]}\n"
    load_config_text(BASE + f"reference: {{max_accel_rad_s2: {left * 0.99}}}\n" + entries)
    with pytest.raises(ConfigError) as info:
        load_config_text(BASE + f"reference: {{max_accel_rad_s2: {left * 1.01}}}\n" + entries)
    assert "reference.max_accel_rad_s2: finger 2:" in str(info.value)


class _HalfRead(SimBackend):
    """A backend whose read, once ``failing``, decodes one finger and then times out."""

    failing = False

    def _read(self, out: Measurement, timeout_s: float) -> bool:
        if not self.failing:
            return super()._read(out, timeout_s)
        out.lvdt_m[:3] = [9.0, 9.0, 9.0]  # a CAN frame decoded, then the rest never comes
        raise HalTimeoutError("no LVDT frame")


def test_a_read_that_fails_half_way_leaves_no_physical_reading_in_the_measurement() -> None:
    """With a map, the backend reads into its own buffer; the measurement the controller,
    the recordings and an ``enable`` see changes only when a read succeeds."""
    cfg = load_config_text(
        "hal:\n  backend: sim\n  sim: {initial_pose_deg: [[10, 0], [10, 120], [10, 240]]}\n"
        "fingers:\n  - {lvdt_channels: [2, 3, 1]}\n"
    )
    sim = _HalfRead(cfg.finger, cfg.control.rate_hz, cfg.hal.sim)
    tick = ControlTick(
        sim, compose.controller(cfg), compose.supervisor(cfg), None, compose.channels(cfg)
    )
    sim.open()
    tick.start()
    tick(0, 0.0)
    before = list(tick.measurement.lvdt_m)
    assert all(abs(z) > 1e-5 for z in before[:3])
    sim.failing = True
    tick(1, 0.0)
    assert tick.measurement.lvdt_m == before
