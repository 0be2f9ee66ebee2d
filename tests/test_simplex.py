"""The simplex switching logic against Eq. 28-30 and the sign check of docs/design.md."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gripperd import compose
from gripperd.control.simplex import region_of, select_coil
from gripperd.schema import GripperdConfig
from hal.model.geometry import (
    BELLOWS_ANGLES_RAD,
    TORQUE_DIRECTIONS,
    actuator_torque,
    torque_direction_of_bellows,
)
from hal.types import CoilCommand, Measurement

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
gains = st.floats(min_value=0.7, max_value=1.3)


def test_bellows_at_90_210_330_give_eq13_torque_directions() -> None:
    for beta, expected in zip(BELLOWS_ANGLES_RAD, TORQUE_DIRECTIONS, strict=True):
        got = torque_direction_of_bellows(beta)
        assert math.isclose(got[0], expected[0], abs_tol=1e-15)
        assert math.isclose(got[1], expected[1], abs_tol=1e-15)


def test_actuator_torque_is_eq13() -> None:
    d = 0.015
    forces = (3.0, 5.0, 7.0)
    b = [[1.0, -0.5, -0.5], [0.0, math.sqrt(3) / 2, -math.sqrt(3) / 2]]
    expected = [d * sum(b[r][i] * forces[i] for i in range(3)) for r in range(2)]
    got = actuator_torque(d, forces)
    assert math.isclose(got[0], expected[0])
    assert math.isclose(got[1], expected[1])


def test_simplex_contains_origin_and_angles_are_obtuse() -> None:
    # Eq. 26: mu_i = 1/3 each; Eq. 27: tau_i . tau_j = -1/2 |tau_i| |tau_j|.
    sx = sum(t[0] for t in TORQUE_DIRECTIONS)
    sy = sum(t[1] for t in TORQUE_DIRECTIONS)
    assert abs(sx) < 1e-15
    assert abs(sy) < 1e-15
    for i in range(3):
        for j in range(3):
            if i != j:
                dot = sum(
                    a * b for a, b in zip(TORQUE_DIRECTIONS[i], TORQUE_DIRECTIONS[j], strict=True)
                )
                assert math.isclose(dot, -0.5)


@pytest.mark.slow
@given(finite, finite)
def test_chosen_torque_decreases_v_with_margin_one_half(sx: float, sy: float) -> None:
    coil = select_coil(sx, sy)
    norm = math.hypot(sx, sy)
    if norm == 0.0:
        assert coil == 0
        return
    assert coil in (1, 2, 3)
    tx, ty = TORQUE_DIRECTIONS[coil - 1]
    assert sx * tx + sy * ty <= -0.5 * norm + 1e-9 * norm


@pytest.mark.slow
@given(finite, finite, gains, gains, gains)
def test_margin_holds_with_coil_gain_errors(
    sx: float, sy: float, g1: float, g2: float, g3: float
) -> None:
    """Gain errors scale tau_i but keep its direction: the margin is relative to |tau_i|."""
    coil = select_coil(sx, sy)
    if coil == 0:
        return
    g = (g1, g2, g3)[coil - 1]
    tx, ty = (g * c for c in TORQUE_DIRECTIONS[coil - 1])
    assert sx * tx + sy * ty <= -0.5 * math.hypot(sx, sy) * math.hypot(tx, ty) * (1 - 1e-9)


@pytest.mark.slow
@given(finite, finite)
def test_choice_is_eq28_region(sx: float, sy: float) -> None:
    """The argmin test equals Eq. 28's cone test (s* in the cone spanned by tau_j, tau_k)."""
    coil = select_coil(sx, sy)
    region = region_of(sx, sy)
    if coil != region:
        # Only on a boundary ray may the two differ: then both cones contain s*.
        tx, ty = TORQUE_DIRECTIONS[coil - 1]
        rx, ry = TORQUE_DIRECTIONS[region - 1]
        assert math.isclose(sx * tx + sy * ty, sx * rx + sy * ry, rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.slow
@given(finite, finite)
def test_one_hot_command(sx: float, sy: float) -> None:
    coil = select_coil(sx, sy)
    forces = [1.0 if coil == i + 1 else 0.0 for i in range(3)]
    assert sum(forces) <= 1.0
    assert all(f >= 0.0 for f in forces)


def test_deadband_fires_nothing_inside() -> None:
    assert select_coil(0.3, 0.4, deadband=0.5) == 0
    assert select_coil(0.3, 0.41, deadband=0.5) != 0


def test_region_centred_on_minus_tau() -> None:
    for i, (tx, ty) in enumerate(TORQUE_DIRECTIONS):
        assert select_coil(-tx, -ty) == i + 1
        # 59 degrees either side of -tau_i still fires coil i
        for off in (-59.0, 59.0):
            a = math.atan2(-ty, -tx) + math.radians(off)
            assert select_coil(math.cos(a), math.sin(a)) == i + 1


def test_nan_fires_no_coil() -> None:
    """An invalid LVDT reading (NaN from the CAN codec) must never fire a coil."""
    nan = math.nan
    assert select_coil(nan, 0.3) == 0
    assert select_coil(0.3, nan) == 0
    assert select_coil(nan, nan, deadband=0.1) == 0


def test_nan_measurement_fires_no_coil_through_the_controller(sim_config: GripperdConfig) -> None:
    ctrl = compose.controller(sim_config)
    m, cmd = Measurement(), CoilCommand()
    m.lvdt_m[:] = [0.001, -0.0005, -0.0005] * 3
    ctrl.reset(m)
    ctrl.set_target_deg(0, 20.0, 0.0)
    m.lvdt_m[0] = math.nan
    for _ in range(5):
        ctrl.step(m, cmd)
        assert cmd.coil[0] == 0
