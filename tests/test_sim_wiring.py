"""A simulated gripper wrong in known ways (``hal.sim.fingers``, issue 13 item 8).

Each fault is checked against an independent reference: a correctly wired twin driven on
the channel the fault maps to, the analytic acceleration ``d F tau_i / I`` of a coil at
rest, the natural frequency ``sqrt(k / I)`` of small free oscillations, the readings of a
nominal twin transformed by hand; and the node answers SYNCs with the miswired readings.
Semantics: docs/design.md, *Wiring faults*.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
import random
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from gripperd import compose
from gripperd.errors import ConfigError
from gripperd.schema import GripperdConfig, load_config, load_config_text
from hal.can import codec
from hal.can import protocol as p
from hal.model.params import FingerParams
from hal.sim.backend import SimBackend
from hal.sim.config import SimConfig, SimFinger
from hal.types import CoilCommand, Measurement
from tests.hal_support import coil_command

ROOT = Path(__file__).resolve().parent.parent
PARAMS = FingerParams()
RATE_HZ = 2000.0
GAINS = ((1.3, 0.7, 1.0), (0.9, 1.1, 1.2), (1.05, 0.95, 0.8))
PERMUTATIONS = list(itertools.permutations((1, 2, 3)))

# Independent of hal.model.geometry: the bellows at 90, 210 and 330 deg on the circle of
# radius d; a bellow at angle b pushing up with F has the body torque d F (sin b, -cos b).
_ANGLES_DEG = (90.0, 210.0, 330.0)
TAU = tuple((math.sin(math.radians(b)), -math.cos(math.radians(b))) for b in _ANGLES_DEG)


def backend(sim: SimConfig, params: FingerParams = PARAMS, rate_hz: float = RATE_HZ) -> SimBackend:
    b = SimBackend(params, rate_hz, sim)
    b.open()
    return b


def fingers(*entries: SimFinger) -> tuple[SimFinger, ...]:
    return entries


def random_commands(seed: int, n: int) -> list[tuple[tuple[int, int, int], tuple[float, ...]]]:
    """Seeded commands: a channel 0..3 and a level per finger, small enough to stay in."""
    rng = random.Random(seed)
    return [
        (
            (rng.randrange(4), rng.randrange(4), rng.randrange(4)),
            (rng.uniform(0, 0.3), rng.uniform(0, 0.3), rng.uniform(0, 0.3)),
        )
        for _ in range(n)
    ]


def command(coils: tuple[int, int, int], levels: tuple[float, ...]) -> CoilCommand:
    cmd = CoilCommand()
    for f in range(3):
        cmd.coil[f] = coils[f]
        cmd.force_fraction[f] = levels[f]
    return cmd


# -- coils ------------------------------------------------------------------------------------


@pytest.mark.parametrize("perm", PERMUTATIONS)
def test_a_permuted_finger_moves_as_a_correct_one_driven_on_the_mapped_bellow(
    perm: tuple[int, int, int],
) -> None:
    """Channel j of the miswired finger acts on bellow perm[j-1], with channel j's gain."""
    miswired = backend(
        SimConfig(
            coil_gain_errors=GAINS,
            fingers=fingers(
                SimFinger(coil_bellows=perm), SimFinger(), SimFinger(coil_bellows=perm)
            ),
        )
    )
    # The twin's gain of bellow perm[j-1] is the miswired channel j's: gains stay with
    # the physical channel, not with the bellow.
    twin_gains = [list(g) for g in GAINS]
    for f in (0, 2):
        for j in (1, 2, 3):
            twin_gains[f][perm[j - 1] - 1] = GAINS[f][j - 1]
    twin = backend(SimConfig(coil_gain_errors=tuple((g[0], g[1], g[2]) for g in twin_gains)))
    a, b = Measurement(), Measurement()
    for coils, levels in random_commands(1, 600):
        miswired.write(command(coils, levels))
        mapped = tuple(perm[c - 1] if c and f != 1 else c for f, c in enumerate(coils))
        twin.write(command((mapped[0], mapped[1], mapped[2]), levels))
        miswired.read(a)
        twin.read(b)
        assert a.lvdt_m == b.lvdt_m
    for f in range(3):
        assert miswired.true_state(f) == twin.true_state(f)
        assert miswired.coil_forces_n(f) == twin.coil_forces_n(f)
    assert max(abs(x) for x in miswired.true_state(0)) > 1e-3  # it did move


def _acceleration_at_rest(
    sim: SimConfig, params: FingerParams, coils: tuple[int, int, int]
) -> tuple[list[tuple[float, float]], SimBackend]:
    """(p1, p2)'' of each finger near rest, full level on ``coils``, no lag: over the
    second short tick (the first one's RK4 starts from the forces before the command)."""
    rate = 1e5
    dt = 1.0 / rate
    b = backend(sim, params, rate)
    m = Measurement()
    b.write(coil_command(*coils))
    b.read(m)
    v0 = [b.true_state(f)[2:] for f in range(3)]
    b.read(m)
    # a constant torque from (nearly) rest: dv = a dt, to O(a dt^2) of the position terms
    acc = [
        ((b.true_state(f)[2] - v0[f][0]) / dt, (b.true_state(f)[3] - v0[f][1]) / dt)
        for f in range(3)
    ]
    return acc, b


@pytest.mark.parametrize("perm", [(1, 2, 3), (3, 1, 2)])
def test_a_reversed_coil_pulls_its_bellow(perm: tuple[int, int, int]) -> None:
    """The analytic acceleration at rest of channel j: -d F g_j tau_b / I, b = perm[j-1]."""
    force = 12.0
    entry = SimFinger(
        coil_bellows=perm,
        coil_reversed=(False, True, False),
        coil_force_n=force,
        damping_nms_per_rad=0.0,
        bending_stiffness_nm_per_rad=0.0,
        actuator_lag_s=0.0,
    )
    sim = SimConfig(dead_time_ticks=0, coil_gain_errors=GAINS, fingers=(entry, entry, entry))
    inertia = PARAMS.mass_kg * PARAMS.length_m**2 / 3.0
    for j in (1, 2, 3):
        acc, b = _acceleration_at_rest(sim, PARAMS, (j, j, j))
        sign = -1.0 if j == 2 else 1.0
        tau = TAU[perm[j - 1] - 1]
        for f in range(3):
            scale = sign * PARAMS.lever_arm_m * force * GAINS[f][j - 1] / inertia
            assert acc[f][0] == pytest.approx(scale * tau[0], rel=1e-6, abs=1e-6)
            assert acc[f][1] == pytest.approx(scale * tau[1], rel=1e-6, abs=1e-6)
            forces = b.coil_forces_n(f)  # no lag: the bellow's force is there at once
            assert forces[perm[j - 1] - 1] == pytest.approx(sign * force * GAINS[f][j - 1])
            assert sum(1 for x in forces if x) == 1


def test_a_reversed_coil_relaxes_to_zero_without_subnormals() -> None:
    sim = SimConfig(fingers=(SimFinger(coil_reversed=(True, True, True)),))
    b = backend(sim)
    m = Measurement()
    b.write(coil_command(1, 0, 0, level=0.2))
    for _ in range(20):
        b.read(m)
    assert b.coil_forces_n(0)[0] < -1.0
    b.write(CoilCommand())
    for _ in range(4000):  # two seconds: the lag's decay far below 1e-300
        b.read(m)
    assert b.coil_forces_n(0) == (0.0, 0.0, 0.0)


def test_a_dead_coil_gives_no_motion_and_the_others_still_work() -> None:
    sim = SimConfig(dead_time_ticks=0, fingers=(SimFinger(coil_dead=(False, True, False)),))
    b = backend(sim)
    m = Measurement()
    for _ in range(200):
        b.write(coil_command(2, 2, 0, level=0.2))
        b.read(m)
    assert b.true_state(0) == (0.0, 0.0, 0.0, 0.0)
    assert b.coil_forces_n(0) == (0.0, 0.0, 0.0)
    assert m.lvdt_m[0:3] == [0.0, 0.0, 0.0]
    assert max(abs(x) for x in b.true_state(1)) > 1e-2  # the same command on finger 1
    b.write(coil_command(1, 0, 0))
    b.read(m)
    assert b.coil_forces_n(0)[0] > 0.0


def test_per_finger_coil_force_and_lag() -> None:
    sim = SimConfig(
        dead_time_ticks=0,
        actuator_lag_s=1e-3,
        fingers=(SimFinger(), SimFinger(coil_force_n=25.0, actuator_lag_s=4e-3)),
    )
    b = backend(sim)
    b.write(coil_command(3, 3, 3))
    b.read(Measurement())
    dt = 1.0 / RATE_HZ
    assert b.coil_forces_n(0)[2] == pytest.approx(20.0 * -math.expm1(-dt / 1e-3), rel=1e-12)
    assert b.coil_forces_n(1)[2] == pytest.approx(25.0 * -math.expm1(-dt / 4e-3), rel=1e-12)
    assert b.coil_forces_n(2)[2] == pytest.approx(20.0 * -math.expm1(-dt / 1e-3), rel=1e-12)
    assert b.plant_params[1].coil_force_n == 25.0
    assert b.plant_params[0] is PARAMS
    assert b.actuators.gains == ((1.0, 1.0, 1.0),) * 3  # per physical channel, unchanged


# -- per-finger mechanics ---------------------------------------------------------------------


def _period_s(b: SimBackend, finger: int, seconds: float) -> float:
    """Mean period of the free oscillation of p1, from its upward zero crossings."""
    m = Measurement()
    dt = b.period_s
    crossings: list[float] = []
    last = b.true_state(finger)[0]
    for k in range(int(seconds / dt)):
        b.read(m)
        now = b.true_state(finger)[0]
        if last < 0.0 <= now:
            crossings.append((k + last / (last - now)) * dt)  # linear interpolation
        last = now
    assert len(crossings) >= 5
    return (crossings[-1] - crossings[0]) / (len(crossings) - 1)


def test_per_finger_stiffness_sets_the_natural_frequency() -> None:
    """Small free oscillations, no damping: period 2 pi / sqrt(k / I), per finger."""
    still = SimFinger(damping_nms_per_rad=0.0)
    stiffer = SimFinger(damping_nms_per_rad=0.0, bending_stiffness_nm_per_rad=0.165)
    sim = SimConfig(
        initial_pose_deg=((0.5, 0.0), (0.5, 0.0), (0.5, 0.0)),
        fingers=(still, stiffer, still),
    )
    b = backend(sim)
    inertia = PARAMS.mass_kg * PARAMS.length_m**2 / 3.0
    for f, k in ((0, 0.15), (1, 0.165)):
        b.reset()
        expected = 2.0 * math.pi / math.sqrt(k / inertia)
        assert _period_s(b, f, 3.0) == pytest.approx(expected, rel=2e-4)
    assert b.plant_params[1].bending_stiffness_nm_per_rad == 0.165
    assert b.plant_params[2].bending_stiffness_nm_per_rad == PARAMS.bending_stiffness_nm_per_rad


def test_per_finger_damping_sets_the_decay() -> None:
    """Amplitude decays as exp(-b t / (2 I)) (small oscillations)."""
    sim = SimConfig(
        initial_pose_deg=((0.5, 90.0), (0.5, 90.0), (0.5, 90.0)),
        fingers=(SimFinger(), SimFinger(damping_nms_per_rad=0.008)),
    )
    b = backend(sim)
    inertia = PARAMS.mass_kg * PARAMS.length_m**2 / 3.0
    m = Measurement()
    peaks: list[list[float]] = [[], [], []]
    prev = [b.true_state(f)[3] for f in range(3)]
    for _ in range(int(1.0 * RATE_HZ)):
        b.read(m)
        for f in range(3):
            v = b.true_state(f)[3]
            if prev[f] > 0.0 >= v:  # a maximum of p2
                peaks[f].append(b.true_state(f)[1])
            prev[f] = v
    for f, damping in ((0, PARAMS.damping_nms_per_rad), (1, 0.008)):
        ratio = peaks[f][1] / peaks[f][0]
        omega0 = math.sqrt(PARAMS.bending_stiffness_nm_per_rad / inertia)
        zeta_omega = damping / (2.0 * inertia)
        period = 2.0 * math.pi / math.sqrt(omega0**2 - zeta_omega**2)
        assert ratio == pytest.approx(math.exp(-zeta_omega * period), rel=2e-3)


# -- LVDTs ------------------------------------------------------------------------------------

LVDT_FAULTS = (
    SimFinger(lvdt_bellows=(2, 1, 3), lvdt_offset_m=(3e-5, -2e-5, 0.0)),
    SimFinger(lvdt_bellows=(1, 3, 2), lvdt_reversed=(False, True, False)),
    SimFinger(lvdt_bellows=(3, 1, 2), lvdt_gain=(1.1, 0.9, 1.0), lvdt_offset_m=(0, 0, 4e-5)),
)


def _expected(entry: SimFinger, nominal: list[float]) -> list[float]:
    """The physical channels of a finger from its bellows' nominal readings [m]."""
    return [
        (-1.0 if entry.lvdt_reversed[j] else 1.0)
        * entry.lvdt_gain[j]
        * nominal[entry.lvdt_bellows[j] - 1]
        + entry.lvdt_offset_m[j]
        for j in range(3)
    ]


def _lvdt_pair(quantize: bool) -> tuple[SimBackend, SimBackend]:
    noisy = SimConfig(
        lvdt_noise_m=2e-6,
        disturbance_amplitude_m=1e-6,
        coil_crosstalk_m_per_n=1e-8,
        lvdt_quantization=quantize,
        seed=4,
    )
    return backend(dataclasses.replace(noisy, fingers=LVDT_FAULTS)), backend(noisy)


def _drive_both(a: SimBackend, b: SimBackend, n: int) -> Iterator[tuple[Measurement, Measurement]]:
    ma, mb = Measurement(), Measurement()
    for coils, levels in random_commands(2, n):
        a.write(command(coils, levels))
        b.write(command(coils, levels))
        a.read(ma)
        b.read(mb)
        yield ma, mb


def test_lvdt_map_sign_gain_offset_transform_the_nominal_readings_exactly() -> None:
    """No quantisation: reading j = sign gain (bellow's reading, noise included) + offset."""
    miswired, twin = _lvdt_pair(quantize=False)
    for ma, mb in _drive_both(miswired, twin, 500):
        for f, entry in enumerate(LVDT_FAULTS):
            want = _expected(entry, mb.lvdt_m[3 * f : 3 * f + 3])
            assert ma.lvdt_m[3 * f : 3 * f + 3] == pytest.approx(want, rel=1e-15, abs=1e-18)
    assert miswired.true_state(0) == twin.true_state(0)  # the LVDTs only read


def test_quantised_miswired_readings_are_within_a_count_of_the_transformed() -> None:
    miswired, twin = _lvdt_pair(quantize=True)
    exact_m, exact_twin = _lvdt_pair(quantize=False)
    count = 1.0 / PARAMS.lvdt_counts_per_m
    worst = 0.0
    for (ma, mb), (ea, _) in zip(
        _drive_both(miswired, twin, 500), _drive_both(exact_m, exact_twin, 500), strict=True
    ):
        for f, entry in enumerate(LVDT_FAULTS):
            want = _expected(entry, mb.lvdt_m[3 * f : 3 * f + 3])
            for j in range(3):
                got = ma.lvdt_m[3 * f + j]
                assert abs(got / count - round(got / count)) < 1e-6  # whole counts
                # both roundings: half a count each, the twin's scaled by the gain
                bound = 0.5 * (1.0 + entry.lvdt_gain[j]) * count
                assert abs(got - want[j]) <= bound + 1e-12
                worst = max(worst, abs(got - want[j]) / count)
                # against the unrounded truth: this sample's own rounding only
                assert abs(got - ea.lvdt_m[3 * f + j]) <= 0.5 * count + 1e-12
    assert worst > 0.1  # the comparison saw rounding at all


def test_lvdt_offsets_read_at_rest_in_whole_counts() -> None:
    entry = SimFinger(lvdt_offset_m=(2.5e-5, -4.1e-5, 1e-6), lvdt_gain=(1.2, 1.0, 0.8))
    b = backend(SimConfig(fingers=(entry,)))
    m = Measurement()
    b.read(m)
    counts = [round(x * PARAMS.lvdt_counts_per_m) for x in m.lvdt_m[:3]]
    assert counts == [50, -82, 2]
    assert m.lvdt_m[3:] == [0.0] * 6


def test_the_timed_lvdt_offset_fault_still_adds_on_top() -> None:
    from hal.sim.config import SimFault  # noqa: PLC0415

    fault = SimFault(kind="lvdt_offset", finger=0, offset_m=(1e-5, 0.0, 0.0), duration_s=10.0)
    entry = SimFinger(lvdt_offset_m=(1e-5, 0.0, 0.0))
    b = backend(SimConfig(fingers=(entry,), faults=(fault,)))
    m = Measurement()
    b.read(m)
    assert m.lvdt_m[0] == pytest.approx(2e-5, abs=1e-12)


def test_a_correctly_built_finger_list_changes_nothing() -> None:
    """Entries at their defaults run exactly the default simulated gripper."""
    noisy = SimConfig(lvdt_noise_m=2e-6, coil_gain_error_max=0.3, seed=7)
    a = backend(dataclasses.replace(noisy, fingers=(SimFinger(), SimFinger(), SimFinger())))
    b = backend(noisy)
    for ma, mb in _drive_both(a, b, 300):
        assert ma.lvdt_m == mb.lvdt_m
    assert a.true_state(2) == b.true_state(2)


# -- configuration ----------------------------------------------------------------------------


def _load(fingers_yaml: str) -> GripperdConfig:
    return load_config_text("hal:\n  sim:\n    fingers:\n" + fingers_yaml, "t.yaml")


def test_the_yaml_keys_load() -> None:
    cfg = _load(
        "      - {}\n"
        "      - coil_bellows: [2, 3, 1]\n"
        "        coil_reversed: [false, true, false]\n"
        "        coil_dead: [true, false, false]\n"
        "        lvdt_bellows: [1, 3, 2]\n"
        "        lvdt_gain: [1.1, 1, 0.9]\n"
        "        lvdt_offset_m: [1e-5, 0, -2e-5]\n"
        "        bending_stiffness_nm_per_rad: 0.2\n"
    )
    entry = cfg.hal.sim.fingers[1]
    assert entry.coil_bellows == (2, 3, 1)
    assert entry.coil_reversed == (False, True, False)
    assert entry.lvdt_offset_m == (1e-5, 0.0, -2e-5)
    assert cfg.hal.sim.fingers[0] == SimFinger()
    assert cfg.hal.sim.finger_as_built(2) == SimFinger()
    assert compose.sim_backend(cfg).plant_params[1].bending_stiffness_nm_per_rad == 0.2


@pytest.mark.parametrize(
    ("text", "key", "message"),
    [
        ("      - {}\n      - coil_bellows: [1, 1, 3]\n", "fingers[1].coil_bellows", "permutation"),
        ("      - lvdt_bellows: [3, 2, 2]\n", "fingers[0].lvdt_bellows", "permutation"),
        ("      - coil_bellows: [0, 1, 2]\n", "fingers[0].coil_bellows[0]", ">= 1"),
        ("      - lvdt_gain: [1, 0, 1]\n", "fingers[0].lvdt_gain[1]", "> 0"),
        ("      - coil_dead: [true]\n", "fingers[0].coil_dead", "3 entries"),
        ("      - lvdt_offset_m: [0.5, 0, 0]\n", "fingers[0].lvdt_offset_m[0]", "<= 0.1"),
        ("      - {}\n" * 4, "hal.sim.fingers", "at most 3 entries"),
        ("      - coil_bellow: [1, 2, 3]\n", "fingers[0].coil_bellow", "coil_bellows"),
    ],
)
def test_configuration_errors_name_the_key_and_the_finger(
    text: str, key: str, message: str
) -> None:
    with pytest.raises(ConfigError) as err:
        _load(text)
    assert key in str(err.value), str(err.value)
    assert message in str(err.value), str(err.value)


def test_a_backend_built_in_code_validates_the_entries_too() -> None:
    bad = SimConfig(fingers=(SimFinger(), SimFinger(lvdt_bellows=(1, 2, 2))))
    with pytest.raises(ValueError, match=r"hal\.sim\.fingers\[1\]\.lvdt_bellows: must be a perm"):
        SimBackend(PARAMS, RATE_HZ, bad)


def test_the_uncommissioned_demonstration_config_is_wrong_as_its_header_says() -> None:
    cfg = load_config(ROOT / "config" / "sim-uncommissioned.yaml")
    sim = cfg.hal.sim
    assert sim.finger_as_built(0).coil_bellows == (2, 1, 3)
    assert any(sim.finger_as_built(0).lvdt_offset_m)
    assert sim.finger_as_built(1).lvdt_bellows == (1, 3, 2)
    stiffness = sim.finger_as_built(1).bending_stiffness_nm_per_rad
    assert stiffness == pytest.approx(1.1 * cfg.finger.bending_stiffness_nm_per_rad)
    assert sim.coil_gain_errors is not None
    assert sim.coil_gain_errors[2] == (1.3, 0.7, 1.0)
    assert any(sim.finger_as_built(2).lvdt_offset_m)
    shipped = load_config(ROOT / "config" / "sim.yaml")
    assert cfg.control_socket.path != shipped.control_socket.path
    assert cfg.record.directory != shipped.record.directory


# -- the node ---------------------------------------------------------------------------------


@functools.cache
def _sim_yaml() -> GripperdConfig:
    return load_config(ROOT / "config" / "sim.yaml")


def _with_sim(cfg: GripperdConfig, **sim: object) -> GripperdConfig:
    section = dataclasses.replace(cfg.hal.sim, **sim)  # type: ignore[arg-type]
    return dataclasses.replace(cfg, hal=dataclasses.replace(cfg.hal, sim=section))


class NodeRig:
    """A started node on a fake clock, its answers decoded (tests/test_node.py's way)."""

    def __init__(self, cfg: GripperdConfig) -> None:
        self.layout = p.LAYOUTS[cfg.hal.can.layout]
        self.sent: list[can.Message] = []
        self.node = compose.node(cfg, self.sent.append)
        self.now = 0.0
        self.node.start(self.now)
        self.seq = -1
        self.beat = 0
        self.cpm = cfg.finger.lvdt_counts_per_m

    def feed(self, frame_id: int, data: bytes) -> list[can.Message]:
        before = len(self.sent)
        self.node.handle(
            can.Message(arbitration_id=frame_id, data=data, is_extended_id=False), self.now
        )
        return self.sent[before:]

    def sync(self) -> Measurement:
        self.seq += 1
        frames = self.feed(self.layout.sync.frame_id, codec.encode_sync(self.seq))
        out = Measurement()
        lvdt = [f for f in frames if f.arbitration_id in self.layout.lvdt_ids]
        if self.layout.fd:
            codec.decode_lvdt_all(bytes(lvdt[0].data), out, 1.0 / self.cpm)
        else:
            for finger, frame in enumerate(lvdt):
                codec.decode_lvdt_finger(bytes(frame.data), finger, out, 1.0 / self.cpm)
        return out

    def command(self, cmd: CoilCommand) -> None:
        self.feed(self.layout.command.frame_id, codec.encode_command(self.seq & 0xFF, cmd))

    def heartbeat(self) -> None:
        self.feed(
            p.FrameId.HEARTBEAT_GRIPPERD,
            codec.encode_heartbeat(p.NodeState.ACTIVE, 0, self.beat),
        )
        self.beat += 1

    def advance(self) -> None:
        self.now += self.node.sim.period_s
        self.node.poll(self.now)


MISWIRED = (
    SimFinger(coil_bellows=(2, 1, 3), lvdt_offset_m=(3e-5, -2e-5, 1e-5)),
    SimFinger(lvdt_bellows=(1, 3, 2), coil_reversed=(False, False, True)),
    SimFinger(lvdt_gain=(1.0, 0.9, 1.1), lvdt_offset_m=(0.0, 0.0, -3e-5)),
)


def test_the_node_answers_syncs_with_the_miswired_readings() -> None:
    quiet = _with_sim(
        _sim_yaml(), lvdt_noise_m=0.0, initial_pose_deg=((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    )
    rig = NodeRig(_with_sim(quiet, fingers=MISWIRED))
    rig.heartbeat()
    at_rest = rig.sync()  # the offsets alone, in whole counts
    want = [round(x * rig.cpm) for e in MISWIRED for x in e.lvdt_offset_m]
    assert [round(x * rig.cpm) for x in at_rest.lvdt_m] == want
    # against a correctly wired twin driven on the bellows the miswired channels reach
    twin = compose.sim_backend(_with_sim(quiet, coil_gain_errors=((1.0,) * 3,) * 3))
    rig2 = NodeRig(_with_sim(quiet, fingers=MISWIRED, coil_gain_errors=((1.0,) * 3,) * 3))
    twin.open()
    rig2.heartbeat()
    expected = Measurement()
    rng = random.Random(5)
    for k in range(400):
        got = rig2.sync()
        twin.read(expected)
        for f, entry in enumerate(MISWIRED):
            want_f = _expected(entry, expected.lvdt_m[3 * f : 3 * f + 3])
            for j in range(3):
                bound = (0.5 + 0.5 * entry.lvdt_gain[j]) / rig2.cpm + 1e-12
                assert abs(got.lvdt_m[3 * f + j] - want_f[j]) <= bound
        # finger 1's channel 3 pulls, which no correct finger can: it fires 0..2 only
        coils = [rng.randrange(4), rng.randrange(3), rng.randrange(4)]
        level = rng.uniform(0.05, 0.2)
        sent = coil_command(*coils, level=level)
        rig2.command(sent)
        codec.decode_command(codec.encode_command(0, sent), sent)  # the wire's force levels
        # the twin: finger 0's channels 1 and 2 swapped
        sent.coil[0] = {1: 2, 2: 1}.get(coils[0], coils[0])
        twin.write(sent)
        if k % 100 == 0:
            rig2.heartbeat()
        rig2.advance()
    assert rig2.node.counters.commands_applied >= 400
    assert min(max(abs(x) for x in twin.true_state(f)[:2]) for f in range(3)) > 1e-3  # moved
    for f in range(3):
        assert rig2.node.sim.true_state(f) == twin.true_state(f)


@pytest.mark.parametrize(
    ("entry", "trips"),
    [
        (SimFinger(), True),
        (SimFinger(lvdt_bellows=(2, 1, 3)), True),  # a reflection: |tilt| kept
        (SimFinger(lvdt_bellows=(3, 1, 2)), True),  # a rotation by 120 deg: |tilt| kept
        (SimFinger(lvdt_reversed=(True, False, False)), False),  # it sees a third of it
    ],
)
def test_the_nodes_envelope_sees_the_tilt_its_raw_channels_give(
    entry: SimFinger, trips: bool
) -> None:
    """The node computes the tilt from its raw channels and knows no miswiring: a finger
    held 10 deg along bellow 1 trips a 5 deg envelope, unless LVDT 1 is reversed (the
    closed-form inverse then reads 10 / 3 deg: docs/design.md, Wiring faults)."""
    cfg = _with_sim(
        _sim_yaml(),
        lvdt_noise_m=0.0,
        disturbance_amplitude_m=0.0,
        initial_pose_deg=((10.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        fingers=(entry,),
    )
    can_cfg = dataclasses.replace(cfg.hal.can, node_max_alpha_deg=5.0)
    rig = NodeRig(dataclasses.replace(cfg, hal=dataclasses.replace(cfg.hal, can=can_cfg)))
    rig.heartbeat()
    rig.sync()
    assert (rig.node.fault == p.FaultCode.ENVELOPE) is trips


def test_check_config_says_how_the_simulated_plant_is_built() -> None:
    from gripperd.commands.check_config import describe  # noqa: PLC0415

    lines = describe(load_config(ROOT / "config" / "sim-uncommissioned.yaml"))
    built = [line for line in lines if line.startswith("sim finger")]
    assert built == [
        "sim finger 0   as built: coils -> bellows 2 1 3, LVDT offsets 30 -20 40 um",
        "sim finger 1   as built: stiffness 0.165 N m/rad, LVDTs -> bellows 1 3 2",
        "sim finger 2   as built: LVDT offsets 0 0 -50 um",
    ]
    entry = SimFinger(coil_reversed=(True, False, True), coil_dead=(False, True, False))
    assert entry.describe() == "coil 1,3 reversed, coil 2 dead"
    assert not any(line.startswith("sim finger") for line in describe(_sim_yaml()))
