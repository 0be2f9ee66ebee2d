"""docs/design.md on alpha = 0: phi's LVDT noise grows as 1/sin(alpha); a straight path makes
the naive phi* = atan2(p*) jump by pi, and J* loses rank (det J* = sin alpha)."""

from __future__ import annotations

import math

import numpy as np

from gripperd.control.config import ReferenceConfig
from gripperd.control.reference import TiltReference
from hal.model.kinematics import jacobian_star, tilt_from_polar
from hal.model.lvdt import bellows_from_tilt_exact, tilt_from_bellows

D, H = 0.015, 0.050


def _phi_noise_deg(alpha_deg: float, noise_m: float, n: int = 4000) -> float:
    rng = np.random.default_rng(7)
    p = tilt_from_polar(math.radians(alpha_deg), math.radians(30.0))
    z = np.array(bellows_from_tilt_exact(D, H, *p))
    phis = []
    for _ in range(n):
        zz = z + rng.normal(0.0, noise_m, 3)
        q1, q2 = tilt_from_bellows(D, *zz)
        phis.append(math.atan2(q2, q1))
    return float(np.degrees(np.std(np.unwrap(phis))))


def test_phi_noise_grows_as_one_over_sin_alpha() -> None:
    noise = 1e-6
    wide, narrow = _phi_noise_deg(10.0, noise), _phi_noise_deg(1.0, noise)
    expected = math.sin(math.radians(10.0)) / math.sin(math.radians(1.0))
    assert abs(narrow / wide / expected - 1.0) < 0.1


def test_naive_phi_of_a_path_through_the_centre_jumps_by_pi() -> None:
    ref = TiltReference(ReferenceConfig(), 5e-4)
    ref.reset(*tilt_from_polar(math.radians(10.0), 0.0))
    ref.set_target(*tilt_from_polar(math.radians(10.0), math.pi))
    phis = []
    for _ in range(1000):
        ref.step()
        if math.hypot(ref.p1, ref.p2) > 1e-12:
            phis.append(math.atan2(ref.p2, ref.p1))
    jumps = np.abs(np.diff(phis))
    assert jumps.max() > 0.99 * math.pi  # the polar reference would jump here


def test_jstar_loses_rank_at_the_centre() -> None:
    for a in (0.3, 0.01, 0.0):
        j11, j12, j21, j22 = jacobian_star(a, 0.7)
        assert math.isclose(j11 * j22 - j12 * j21, math.sin(a), abs_tol=1e-15)
