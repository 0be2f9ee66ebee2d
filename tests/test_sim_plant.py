"""The simulated finger (plant, actuators, LVDTs) against independent references."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from hal.model.dynamics import DynamicsCoefficients, mechanical_energy, tilt_acceleration
from hal.model.kinematics import tilt_angle, tilt_from_polar
from hal.model.lvdt import bellows_from_tilt_exact, tilt_from_bellows
from hal.model.params import FingerParams
from hal.sim.actuator import Actuators, draw_gain_factors, lag_decay
from hal.sim.plant import FingerPlant
from hal.sim.sensor import ElectricalPickup, LvdtArray
from tests.hal_support import coil_command

Array = NDArray[np.float64]

PARAMS = FingerParams()
COEF = DynamicsCoefficients.from_params(PARAMS)
F = PARAMS.coil_force_n
RATE_HZ = 2000.0
PERIOD = 1.0 / RATE_HZ
LAG = 1e-3
S32 = math.sqrt(3.0) / 2.0
EQ13 = np.array([[1.0, -0.5, -0.5], [0.0, S32, -S32]])  # Eq. 13, written out again


# -- reference: scipy on the ODE with the lag as three more states ------------------------------
def reference(coils: Sequence[int], p0: tuple[float, float], lag: float = LAG) -> Array:
    """``(p1, p2, v1, v2, f1, f2, f3)`` after each tick, DOP853 at rtol 1e-12, tick by tick."""
    d = PARAMS.lever_arm_m
    y = np.array([*p0, 0.0, 0.0, 0.0, 0.0, 0.0])
    out = np.empty((len(coils), 7))
    for k, coil in enumerate(coils):
        target = np.zeros(3)
        if coil:
            target[coil - 1] = F

        def rhs(t: float, y: Array, target: Array = target) -> Array:
            tx, ty = d * EQ13 @ y[4:]
            a1, a2 = tilt_acceleration(COEF, y[0], y[1], y[2], y[3], tx, ty)
            return np.array([y[2], y[3], a1, a2, *((target - y[4:]) / lag)])

        sol = solve_ivp(rhs, (0.0, PERIOD), y, method="DOP853", rtol=1e-12, atol=1e-14)
        y = sol.y[:, -1]
        out[k] = y
    return out


def run_plant(coils: Sequence[int], p0: tuple[float, float], substeps: int = 1) -> Array:
    plant = FingerPlant(PARAMS, PERIOD, substeps=substeps, lag_s=LAG, p=p0)
    out = np.empty((len(coils), 7))
    for k, coil in enumerate(coils):
        plant.step(coil, F)
        out[k] = (*plant.state, *plant.forces_n)
    return out


P0 = (0.1, 0.2)
COILS = [int(c) for c in np.random.default_rng(1).integers(0, 4, 200)]


@pytest.fixture(scope="module")
def ref_run() -> Array:
    return reference(COILS, P0)


def _errors(run: Array, ref: Array) -> tuple[float, float, float]:
    e = np.abs(run - ref)
    return (float(e[:, :2].max()), float(e[:, 2:4].max()), float(e[:, 4:].max()))


@pytest.mark.slow
def test_plant_agrees_with_scipy_under_random_switching(ref_run: Array) -> None:
    """200 ticks (0.1 s) of random full-force one-hot switching at 2 kHz, one RK4 step per
    tick: ``|p - p_ref| < 3e-7``, ``|v - v_ref| < 3e-5 1/s`` (measured 1.1e-7 and 1.1e-5,
    with the finger swept over 0.36 in p); the lagged forces are exact."""
    assert np.abs(ref_run[:, :2] - P0).max() > 0.1  # a large motion, not a rest test
    ep, ev, ef = _errors(run_plant(COILS, P0), ref_run)
    assert ep < 3e-7
    assert ev < 3e-5
    assert ef < 1e-10


def test_plant_is_fourth_order(ref_run: Array) -> None:
    e1 = _errors(run_plant(COILS, P0, substeps=1), ref_run)
    e2 = _errors(run_plant(COILS, P0, substeps=2), ref_run)
    assert e1[0] / e2[0] > 12.0  # 2^4 = 16
    assert e1[1] / e2[1] > 12.0


def _rk4_of_the_model(
    state: Sequence[float], forces: Sequence[float], coil: int, force_n: float, h: float
) -> tuple[float, ...]:
    """Textbook RK4 calling ``tilt_acceleration``, torque from the exactly lagged forces."""
    target = np.zeros(3)
    if coil:
        target[coil - 1] = force_n
    f0 = np.asarray(forces, dtype=float)

    def acc(s: float, y: Array) -> Array:
        f = target + (f0 - target) * math.exp(-s / LAG)
        tx, ty = PARAMS.lever_arm_m * EQ13 @ f
        a1, a2 = tilt_acceleration(COEF, y[0], y[1], y[2], y[3], tx, ty)
        return np.array([y[2], y[3], a1, a2])

    y = np.asarray(state, dtype=float)
    k1 = acc(0.0, y)
    k2 = acc(h / 2, y + h / 2 * k1)
    k3 = acc(h / 2, y + h / 2 * k2)
    k4 = acc(h, y + h * k3)
    return tuple(y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))


def test_inlined_rk4_step_equals_rk4_of_the_model() -> None:
    """The plant's written-out acceleration is ``tilt_acceleration``: one plant step equals
    a textbook RK4 step of the model to rounding, from random states, forces and coils."""
    rng = np.random.default_rng(11)
    for trial in range(200):
        p = tuple(rng.uniform(-0.5, 0.5, 2)) if trial % 10 else (0.0, 0.0)
        v = tuple(rng.normal(0.0, 5.0, 2))
        forces = tuple(rng.uniform(0.0, F, 3))
        coil, force_n = int(rng.integers(0, 4)), float(rng.uniform(0.0, F))
        plant = FingerPlant(PARAMS, PERIOD, lag_s=LAG, p=p, v=v, forces_n=forces)
        plant.step(coil, force_n)
        ref = _rk4_of_the_model((*p, *v), forces, coil, force_n, PERIOD)
        got = plant.state
        for i in range(4):
            start = (*p, *v)[i]
            # compare the increments: the acceleration enters them at full weight
            assert got[i] - start == pytest.approx(ref[i] - start, rel=1e-11, abs=1e-15)


def test_lag_is_integrated_exactly() -> None:
    plant = FingerPlant(PARAMS, PERIOD, lag_s=LAG)
    for k in range(1, 11):
        plant.step(2, F)
        expected = F * (1.0 - math.exp(-k * PERIOD / LAG))
        assert plant.forces_n[1] == pytest.approx(expected, rel=1e-14)
        assert plant.forces_n[0] == plant.forces_n[2] == 0.0
    held = plant.forces_n[1]
    plant.step(0, 0.0)
    assert plant.forces_n[1] == pytest.approx(held * math.exp(-PERIOD / LAG), rel=1e-14)


def test_no_lag_means_instant_force() -> None:
    plant = FingerPlant(PARAMS, PERIOD, lag_s=0.0)
    plant.step(3, 7.0)
    assert plant.forces_n == (0.0, 0.0, 7.0)
    assert lag_decay(1e-3, 0.0) == 0.0


def test_torque_directions_come_from_the_geometry() -> None:
    plant = FingerPlant(PARAMS, PERIOD)
    for coil in (1, 2, 3):
        ax, ay = plant.acceleration_per_newton(coil)
        expected = PARAMS.lever_arm_m * EQ13[:, coil - 1] / PARAMS.inertia_kgm2
        np.testing.assert_allclose((ax, ay), expected, rtol=1e-15, atol=1e-15)


# -- actuators ------------------------------------------------------------------------------------
def _simulate(dead_time: int, schedule: Sequence[Sequence[int]]) -> list[tuple[float, ...]]:
    act = Actuators(F, draw_gain_factors(0, 0.0), dead_time)
    plants = [FingerPlant(PARAMS, PERIOD, lag_s=LAG) for _ in range(3)]
    states = []
    for coils in schedule:
        act.write(coil_command(*coils))
        act.advance()
        for f, plant in enumerate(plants):
            plant.step(act.coil[f], act.force_n[f])
        states.append(tuple(x for plant in plants for x in plant.state))
    return states


@pytest.mark.parametrize("dead_time", [1, 2, 5])
def test_dead_time_delays_the_response_by_exactly_n_ticks(dead_time: int) -> None:
    rng = np.random.default_rng(5)
    schedule = [tuple(int(c) for c in rng.integers(0, 4, 3)) for _ in range(60)]
    schedule[:3] = [(1, 2, 3)] * 3  # the first commands move every finger
    prompt = _simulate(0, schedule)
    late = _simulate(dead_time, schedule)
    assert all(x == 0.0 for s in late[:dead_time] for x in s)
    assert late[dead_time:] == prompt[: len(prompt) - dead_time]
    assert prompt[0] != (0.0,) * 12


def test_commands_are_held_between_writes() -> None:
    act = Actuators(F, draw_gain_factors(0, 0.0), 0)
    act.write(coil_command(1, 0, 3, level=0.5))
    for _ in range(3):
        act.advance()
        assert act.coil == [1, 0, 3]
        assert act.force_n == [0.5 * F, 0.0, 0.5 * F]


@pytest.mark.parametrize(
    "bad", [((4, 0, 0), 1.0), ((-1, 0, 0), 1.0), ((1, 0, 0), 1.5), ((1, 0, 0), math.nan)]
)
def test_invalid_commands_are_refused(bad: tuple[tuple[int, int, int], float]) -> None:
    act = Actuators(F, draw_gain_factors(0, 0.0), 1)
    with pytest.raises(ValueError, match="out of range"):
        act.write(coil_command(*bad[0], level=bad[1]))


def test_gain_errors_scale_the_torque_not_its_direction() -> None:
    gains = ((1.3, 0.7, 1.0), (1.0, 1.0, 1.0), (0.8, 1.2, 0.9))
    act = Actuators(F, gains, 0)
    act.write(coil_command(1, 2, 2, level=0.5))
    act.advance()
    assert act.force_n == [0.5 * F * 1.3, 0.5 * F, 0.5 * F * 1.2]
    nominal = FingerPlant(PARAMS, PERIOD, lag_s=LAG)
    scaled = FingerPlant(PARAMS, PERIOD, lag_s=LAG)
    nominal.step(1, 0.5 * F)
    scaled.step(1, act.force_n[0])
    for a, b in zip(scaled.forces_n, nominal.forces_n, strict=True):
        assert a == pytest.approx(1.3 * b, rel=1e-15)
    # from the straight finger at rest, the motion stays along tau_1 = +x
    assert scaled.state[1] == scaled.state[3] == 0.0
    assert scaled.state[2] / nominal.state[2] == pytest.approx(1.3, rel=1e-6)


def test_gain_factors_are_seeded_and_bounded() -> None:
    g = draw_gain_factors(42, 0.3)
    assert g == draw_gain_factors(42, 0.3)
    assert g != draw_gain_factors(43, 0.3)
    values = [x for row in g for x in row]
    assert all(0.7 <= x <= 1.3 for x in values)
    assert len(set(values)) == 9
    assert draw_gain_factors(42, 0.0) == ((1.0, 1.0, 1.0),) * 3


# -- LVDTs ----------------------------------------------------------------------------------------
def _plants_at(*poses_deg: tuple[float, float]) -> list[FingerPlant]:
    return [
        FingerPlant(PARAMS, PERIOD, p=tilt_from_polar(math.radians(a), math.radians(f)))
        for a, f in poses_deg
    ]


POSES = ((20.0, 30.0), (0.0, 0.0), (35.0, -120.0))


def test_lvdt_reads_the_exact_geometry_times_the_area_ratio() -> None:
    plants = _plants_at(*POSES)
    out = [0.0] * 9
    LvdtArray(PARAMS, quantize=False).measure(plants, 0.0, out)
    for f, plant in enumerate(plants):
        z = bellows_from_tilt_exact(PARAMS.lever_arm_m, PARAMS.joint_offset_m, plant.p1, plant.p2)
        np.testing.assert_allclose(
            out[3 * f : 3 * f + 3], PARAMS.area_ratio * np.array(z), atol=1e-17
        )


def test_quantisation_rounds_to_whole_counts() -> None:
    plants = _plants_at(*POSES)
    raw, quant = [0.0] * 9, [0.0] * 9
    LvdtArray(PARAMS, quantize=False).measure(plants, 0.0, raw)
    sensor = LvdtArray(PARAMS, quantize=True)
    sensor.measure(plants, 0.0, quant)
    step = 1.0 / PARAMS.lvdt_counts_per_m
    assert sensor.count_m == step
    for r, q in zip(raw, quant, strict=True):
        counts = q * PARAMS.lvdt_counts_per_m
        assert counts == pytest.approx(round(counts), abs=1e-6)
        assert round(counts) == round(r * PARAMS.lvdt_counts_per_m)
        assert abs(q - r) <= 0.5 * step * (1 + 1e-9)


@pytest.mark.slow
def test_noise_is_seeded_reproducible_and_has_the_rms() -> None:
    rms = 2e-6
    plants = _plants_at((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    n = 5000

    def record(seed: int) -> Array:
        sensor = LvdtArray(PARAMS, seed=seed, noise_m=rms, quantize=False)
        out = [0.0] * 9
        rows = []
        for k in range(n):
            sensor.measure(plants, k * PERIOD, out)
            rows.append(list(out))
        return np.array(rows)

    a, b, c = record(7), record(7), record(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # n = 5000 per channel: the rms estimate has a 1 % standard error
    np.testing.assert_allclose(np.sqrt((a**2).mean(axis=0)), rms, rtol=0.05)
    assert np.sqrt((a**2).mean()) == pytest.approx(rms, rel=0.02)
    assert np.abs(a.mean(axis=0)).max() < 5 * rms / math.sqrt(n)
    corr = np.corrcoef(a.T)
    assert np.abs(corr - np.eye(9)).max() < 0.06  # white across channels too (n > one block)


@pytest.mark.slow
def test_electrical_pickup_is_mains_and_not_common_mode() -> None:
    amp, hz = 1e-6, 50.0
    pickup = ElectricalPickup(amp, hz, 0.3, seed=3)
    sensor = LvdtArray(PARAMS, quantize=False, pickup=pickup)
    plants = _plants_at((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    t = np.arange(2000) * PERIOD  # 1 s: whole periods of 50 and 150 Hz
    out = [0.0] * 9
    rows = []
    for tk in t:
        sensor.measure(plants, float(tk), out)
        rows.append(list(out))
    sig = np.array(rows)
    w = 2 * math.pi * hz
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.sin(3 * w * t), np.cos(3 * w * t)])
    coef, *_ = np.linalg.lstsq(basis, sig, rcond=None)
    fundamental = np.hypot(coef[0], coef[1])
    third = np.hypot(coef[2], coef[3])
    assert np.all((fundamental >= 0.5 * amp * 0.999) & (fundamental <= amp * 1.001))
    np.testing.assert_allclose(third / fundamental, 0.3, rtol=1e-9)
    np.testing.assert_allclose(basis @ coef, sig, atol=1e-18)  # nothing else in it
    # the LVDT inverse does not reject it: the measured tilt moves
    tilt = [tilt_from_bellows(PARAMS.lever_arm_m, *row[:3]) for row in sig]
    assert max(math.hypot(*p) for p in tilt) > 0.1 * amp / PARAMS.lever_arm_m


def test_coil_crosstalk_offsets_the_firing_coils_lvdt() -> None:
    k = 2e-8  # m per N
    plants = _plants_at((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    plants[1].step(2, F)
    out = [0.0] * 9
    LvdtArray(PARAMS, quantize=False, crosstalk_m_per_n=k).measure(plants, 0.0, out)
    clean = [0.0] * 9
    LvdtArray(PARAMS, quantize=False).measure(plants, 0.0, clean)
    diff = np.array(out) - np.array(clean)
    expected = np.zeros(9)
    expected[4] = k * plants[1].forces_n[1]
    np.testing.assert_allclose(diff, expected, atol=1e-20)


# -- whole-plant behaviour ------------------------------------------------------------------------
def test_straight_finger_at_rest_stays_at_rest() -> None:
    plants = _plants_at((0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    out = [1.0] * 9
    for _ in range(2000):
        for plant in plants:
            plant.step(0, 0.0)
    for plant in plants:
        assert plant.state == (0.0, 0.0, 0.0, 0.0)
        assert plant.forces_n == (0.0, 0.0, 0.0)
    LvdtArray(PARAMS).measure(plants, 1.0, out)
    assert out == [0.0] * 9


@pytest.mark.slow
def test_idle_finger_settles_to_exact_zero_without_subnormals() -> None:
    """A coil left off and a finger at rest decay geometrically; the plant flushes them to
    exact zeros (below 1e-75) before their products underflow to slow subnormal floats."""
    i1 = PARAMS.inertia_kgm2
    critical = FingerParams(
        damping_nms_per_rad=2.0 * math.sqrt(PARAMS.bending_stiffness_nm_per_rad * i1)
    )
    plant = FingerPlant(critical, PERIOD, lag_s=LAG, p=(1e-60, -1e-61), forces_n=(1e-50, 0, 0))
    for _ in range(40000):  # 20 s: e^(-17 t) falls far below 1e-75
        plant.step(0, 0.0)
        largest = max(abs(x) for x in plant.state)
        assert largest == 0.0 or largest > 1e-77
        assert all(f == 0.0 or f >= 1e-75 for f in plant.forces_n)
    assert plant.state == (0.0, 0.0, 0.0, 0.0)
    assert plant.forces_n == (0.0, 0.0, 0.0)


def test_released_finger_returns_towards_the_centre() -> None:
    alpha0 = math.radians(20.0)
    plant = FingerPlant(PARAMS, PERIOD, p=tilt_from_polar(alpha0, 0.8))
    energy = [mechanical_energy(PARAMS, *plant.state)]
    for _ in range(int(RATE_HZ)):  # 1 s
        plant.step(0, 0.0)
        energy.append(mechanical_energy(PARAMS, *plant.state))
    assert np.all(np.diff(energy) <= 1e-15)
    assert tilt_angle(plant.p1, plant.p2) < 0.05 * alpha0  # e^-4: b / (2 I1) = 4 1/s


def test_planar_release_is_the_damped_oscillator() -> None:
    """Released in the plane phi = 0, the finger rotates about the fixed x axis by a signed
    angle theta, through the centre: ``I1 th'' + b th' + k th = 0`` exactly, at any
    amplitude, and ``p1 = sin theta``.  Measured: 3e-11 at 25 deg (RK4 error only)."""
    theta0 = math.radians(25.0)
    plant = FingerPlant(PARAMS, PERIOD, p=(math.sin(theta0), 0.0))
    i1 = PARAMS.inertia_kgm2
    zeta = PARAMS.damping_nms_per_rad / (2 * i1)
    wd = math.sqrt(PARAMS.bending_stiffness_nm_per_rad / i1 - zeta * zeta)
    worst = 0.0
    crossings = 0
    for k in range(1, 2001):  # 1 s
        before = plant.p1
        plant.step(0, 0.0)
        crossings += (before > 0.0) != (plant.p1 > 0.0)
        t = k * PERIOD
        theta = theta0 * math.exp(-zeta * t) * (math.cos(wd * t) + zeta / wd * math.sin(wd * t))
        worst = max(worst, abs(plant.p1 - math.sin(theta)))
        assert plant.p2 == 0.0
    assert crossings >= 4
    assert worst < 1e-8
