"""Closed loop on the simulated gripper: steps, the centre, gain errors, rate scaling.

Figures of merit are asserted with bounds that follow from the physics (settling of the
reference, the offset law of docs/design.md), not with the code's own earlier output.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gripperd.batch.metrics import summarize_finger, tip_angle_deg
from gripperd.batch.simulation import SimResult
from gripperd.compose import run_scenario
from gripperd.config.overrides import with_keys
from gripperd.scenario.format import Scenario, ScenarioEvent
from gripperd.schema import GripperdConfig


def _step(duration: float = 0.6) -> Scenario:
    return Scenario(
        duration_s=duration,
        initial_pose_deg=((10.0, 0.0), (10.0, 0.0), (10.0, 0.0)),
        events=(ScenarioEvent(t_s=0.1, finger="all", alpha_deg=20.0, phi_deg=60.0),),
    )


def _centre() -> Scenario:
    return Scenario(
        duration_s=1.0,
        initial_pose_deg=((10.0, 0.0), (10.0, 0.0), (10.0, 0.0)),
        events=(
            ScenarioEvent(t_s=0.05, finger="all", alpha_deg=10.0, phi_deg=180.0),
            ScenarioEvent(t_s=0.5, finger="all", alpha_deg=0.0, phi_deg=0.0),
        ),
    )


def _steady_error_deg(result: SimResult, finger: int, last_s: float = 0.2) -> float:
    tail = result.t_s >= result.t_s[-1] - last_s
    err = tip_angle_deg(result.tilt[tail, finger], result.tilt_target[tail, finger])
    return float(np.sqrt(np.mean(err**2)))


def test_step_settles_within_bound(sim_config: GripperdConfig) -> None:
    """(10, 0) -> (20, 60) deg with noise and +-30 % gain errors: settled to 1 deg by 0.15 s.

    The reference alone needs about 0.09 s for the 17 deg move at 120 rad/s^2.
    """
    result = run_scenario(sim_config, _step())
    for f in range(3):
        s = summarize_finger(result, f)
        assert s.settling_time_s is not None
        assert 0.07 < s.settling_time_s < 0.15
        assert s.rms_error_deg is not None
        assert s.rms_error_deg < 0.5
        # one coil or none per finger, every tick
        assert set(np.unique(result.coil[:, f])) <= {0, 1, 2, 3}


@pytest.mark.slow
@pytest.mark.parametrize("gains", list(itertools.product((0.7, 1.3), repeat=3)))
def test_convergence_with_coil_gain_errors(
    sim_config: GripperdConfig, gains: tuple[float, ...]
) -> None:
    """Every corner of the +-30 % gain box: the step still settles and holds."""
    table = (gains, gains, gains)
    cfg = with_keys(
        sim_config, hal={"sim": {"coil_gain_errors": table, "coil_gain_error_max": 0.0}}
    )
    result = run_scenario(cfg, _step(0.5))
    for f in range(3):
        s = summarize_finger(result, f)
        assert s.settling_time_s is not None, f"finger {f} with gains {gains} did not settle"
        assert s.settling_time_s < 0.2
        assert _steady_error_deg(result, f) < 0.8


@pytest.mark.slow
def test_path_through_centre_stays_accurate_with_tilt(sim_config: GripperdConfig) -> None:
    """Through alpha = 0 and a hold there: tilt coordinates track the reference closely."""
    result = run_scenario(sim_config, _centre())
    for f in range(3):
        track = tip_angle_deg(result.tilt[:, f], result.tilt_ref[:, f])
        assert track.max() < 1.0
        assert _steady_error_deg(result, f) < 0.3  # holding the straight finger


@pytest.mark.slow
def test_polar_loses_the_centre_where_tilt_does_not(sim_config: GripperdConfig) -> None:
    """docs/design.md: at alpha = 0 phi is undefined and J* singular; the paper's form fails."""
    polar = with_keys(sim_config, control={"coordinates": "polar"})
    tilt_result = run_scenario(sim_config, _centre())
    polar_result = run_scenario(polar, _centre())
    tilt_hold = max(_steady_error_deg(tilt_result, f) for f in range(3))
    polar_hold = max(_steady_error_deg(polar_result, f) for f in range(3))
    assert polar_hold > 3 * tilt_hold


@pytest.mark.slow
def test_offset_shrinks_with_loop_rate(sim_config: GripperdConfig) -> None:
    """docs/design.md: the steady offset is of order (dF/I1) Ts / c, so 4x the rate cuts it."""
    ideal = {"sim": {"lvdt_noise_m": 0.0, "coil_gain_error_max": 0.0}}
    paper = {"integral_gain_per_s2": 0.0}  # the law without the integral term that removes it
    slow = run_scenario(
        with_keys(sim_config, control={**paper, "rate_hz": 1000.0}, hal=ideal), _step()
    )
    fast = run_scenario(
        with_keys(sim_config, control={**paper, "rate_hz": 4000.0}, hal=ideal), _step()
    )
    e_slow = np.mean([_steady_error_deg(slow, f) for f in range(3)])
    e_fast = np.mean([_steady_error_deg(fast, f) for f in range(3)])
    f = sim_config.finger
    bound = math.degrees(f.coil_acceleration_rad_s2 / 1000.0 / sim_config.control.c_per_s)
    assert e_slow < bound  # the order-of-magnitude law, with its constant below 1
    assert e_fast < 0.6 * e_slow


@pytest.mark.slow
def test_integral_term_removes_most_of_the_offset(sim_config: GripperdConfig) -> None:
    """The shipped 400 1/s^2 against the paper's exact law (integral_gain_per_s2: 0)."""
    without = run_scenario(with_keys(sim_config, control={"integral_gain_per_s2": 0.0}), _step(0.8))
    with_i = run_scenario(
        with_keys(sim_config, control={"integral_gain_per_s2": 400.0}), _step(0.8)
    )
    e0 = np.mean([_steady_error_deg(without, f) for f in range(3)])
    e1 = np.mean([_steady_error_deg(with_i, f) for f in range(3)])
    assert e1 < 0.7 * e0


@pytest.mark.slow
def test_circle_is_tracked(sim_config: GripperdConfig) -> None:
    scenario = Scenario(
        duration_s=1.5,
        initial_pose_deg=((15.0, 0.0), (15.0, 0.0), (15.0, 0.0)),
        events=(
            ScenarioEvent(
                t_s=0.0, finger="all", circle_alpha_deg=15.0, circle_period_s=1.0, phi_deg=0.0
            ),
        ),
    )
    result = run_scenario(sim_config, scenario)
    late = result.t_s > 0.3
    for f in range(3):
        err = tip_angle_deg(result.tilt[late, f], result.tilt_target[late, f])
        assert err.max() < 1.0


def test_open_loop_coil_moves_finger_towards_its_torque(sim_config: GripperdConfig) -> None:
    """Open loop: firing coil i tilts the finger along tau_i (Eq. 13 geometry end to end)."""
    scenario = Scenario(
        duration_s=0.03,
        mode="open_loop",
        initial_pose_deg=((0.0, 0.0), (0.0, 0.0), (0.0, 0.0)),
        events=tuple(ScenarioEvent(t_s=0.0, finger=f, coil=f + 1) for f in range(3)),  # type: ignore[arg-type]
    )
    cfg = with_keys(sim_config, hal={"sim": {"coil_gain_error_max": 0.0, "lvdt_noise_m": 0.0}})
    result = run_scenario(cfg, scenario)
    for f, direction in enumerate(
        ((1.0, 0.0), (-0.5, math.sqrt(3) / 2), (-0.5, -math.sqrt(3) / 2))
    ):
        p = result.tilt[-1, f]
        assert np.dot(p, direction) / np.linalg.norm(p) > 0.999
