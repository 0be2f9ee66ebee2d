"""Reference generation: limits, arrival, moving targets, and no jump through the centre."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gripperd.control.config import ReferenceConfig
from gripperd.control.polar import PolarLift, wrap_pi
from gripperd.control.reference import TiltReference
from hal.model.kinematics import tilt_from_polar

DT = 5e-4


def _run(ref: TiltReference, n: int) -> np.ndarray:
    out = np.empty((n, 6))
    for k in range(n):
        ref.step()
        out[k] = (ref.p1, ref.p2, ref.v1, ref.v2, ref.a1, ref.a2)
    return out


@pytest.mark.parametrize(
    ("start", "goal"),
    [((10.0, 0.0), (20.0, 60.0)), ((0.0, 0.0), (25.0, -120.0)), ((15.0, 30.0), (15.0, 210.0))],
)
def test_limits_hold_and_target_is_reached(
    start: tuple[float, float], goal: tuple[float, float]
) -> None:
    cfg = ReferenceConfig()
    ref = TiltReference(cfg, DT)
    ref.reset(*tilt_from_polar(*map(math.radians, start)))
    g = tilt_from_polar(*map(math.radians, goal))
    ref.set_target(*g)
    tr = _run(ref, 2000)
    speed = np.hypot(tr[:, 2], tr[:, 3])
    accel = np.hypot(tr[:, 4], tr[:, 5])
    assert speed.max() <= cfg.max_speed_rad_s * (1 + 1e-9)
    assert accel.max() <= cfg.max_accel_rad_s2 * (1 + 1e-9)
    assert math.hypot(tr[-1, 0] - g[0], tr[-1, 1] - g[1]) < 1e-6
    # position is the integral of velocity (consistency of the three outputs)
    dp = np.diff(tr[:, 0])
    vmid = 0.5 * (tr[1:, 2] + tr[:-1, 2])
    assert np.allclose(dp, vmid * DT, atol=1e-9)


def test_velocity_is_continuous() -> None:
    cfg = ReferenceConfig()
    ref = TiltReference(cfg, DT)
    ref.reset(0.1, 0.0)
    ref.set_target(-0.2, 0.3)
    tr = _run(ref, 1000)
    dv = np.hypot(np.diff(tr[:, 2]), np.diff(tr[:, 3]))
    assert dv.max() <= cfg.max_accel_rad_s2 * DT * (1 + 1e-9)


def test_retarget_while_moving_keeps_velocity_continuous() -> None:
    cfg = ReferenceConfig()
    ref = TiltReference(cfg, DT)
    ref.reset(0.0, 0.0)
    ref.set_target(0.3, 0.0)
    first = _run(ref, 100)
    ref.set_target(0.0, 0.3)
    second = _run(ref, 1500)
    jump = math.hypot(second[0, 2] - first[-1, 2], second[0, 3] - first[-1, 3])
    assert jump <= cfg.max_accel_rad_s2 * DT * (1 + 1e-9)
    assert math.hypot(second[-1, 0], second[-1, 1] - 0.3) < 1e-6


def test_moving_target_is_tracked_without_lag() -> None:
    cfg = ReferenceConfig()
    ref = TiltReference(cfg, DT)
    r, w = 0.2, 2 * math.pi
    ref.reset(r, 0.0)
    err = []
    for k in range(4000):
        t = k * DT
        ref.set_target(
            r * math.cos(w * t),
            r * math.sin(w * t),
            -r * w * math.sin(w * t),
            r * w * math.cos(w * t),
        )
        ref.step()
        t1 = t + DT
        err.append(math.hypot(ref.p1 - r * math.cos(w * t1), ref.p2 - r * math.sin(w * t1)))
    assert max(err[2000:]) < 1e-3


def test_path_through_centre_has_no_phi_jump_in_polar_lift() -> None:
    ref = TiltReference(ReferenceConfig(), DT)
    start = tilt_from_polar(math.radians(10), 0.0)
    ref.reset(*start)
    ref.set_target(*tilt_from_polar(math.radians(10), math.pi))
    lift = PolarLift()
    lift.reset(*start)
    phis, alphas = [], []
    for _ in range(2000):
        ref.step()
        lift.update(ref.p1, ref.p2)
        phis.append(lift.phi)
        alphas.append(lift.alpha)
    assert max(abs(wrap_pi(b - a)) for a, b in itertools.pairwise(phis)) < 1e-9
    assert min(alphas) < math.radians(-9.9)  # alpha went through zero, signed
    assert max(abs(b - a) for a, b in itertools.pairwise(alphas)) < 0.01


def test_polar_lift_rates_match_finite_difference() -> None:
    lift = PolarLift()
    a, f, ad, fd = 0.3, 1.0, 0.7, -2.0
    p = tilt_from_polar(a, f)
    lift.reset(*p)
    h = 1e-6
    q = tilt_from_polar(a + ad * h, f + fd * h)
    v = ((q[0] - p[0]) / h, (q[1] - p[1]) / h)
    got = lift.rates(*v)
    assert got == pytest.approx((ad, fd), rel=1e-4)
