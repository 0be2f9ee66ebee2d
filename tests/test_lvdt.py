"""LVDT kinematics: the exact bellows geometry, the closed-form and exact inverses.

The reference forward map is built here from scratch: the anchor of bellow ``i`` on the
joint's plane, its top on the tip plate rotated by ``Rz(phi) Rx(alpha) Rz(-phi)``, and the
bellow's length minus its rest length ``h``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hal.model import lvdt
from hal.model.geometry import BELLOWS_ANGLES_RAD
from hal.model.kinematics import angle_between_tips, tilt_from_polar
from hal.sim.sensor import bellows_from_tilt

D, H = 0.015, 0.050  # docs/design.md's figures: d = 15 mm, joint 50 mm below the plate


def _rot(alpha: float, phi: float) -> np.ndarray:
    cf, sf, ca, sa = math.cos(phi), math.sin(phi), math.cos(alpha), math.sin(alpha)
    rz = np.array([[cf, -sf, 0.0], [sf, cf, 0.0], [0.0, 0.0, 1.0]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
    out: np.ndarray = rz @ rx @ rz.T
    return out


def bellows_ref(alpha: float, phi: float, d: float = D, h: float = H) -> np.ndarray:
    """Length change [m] of each bellow, from the geometry itself."""
    r = _rot(alpha, phi)
    out = []
    for beta in BELLOWS_ANGLES_RAD:
        anchor = np.array([d * math.cos(beta), d * math.sin(beta), 0.0])
        top = r @ (anchor + np.array([0.0, 0.0, h]))
        out.append(np.linalg.norm(top - anchor) - h)
    return np.array(out)


def _max_closed_form_error_deg(alpha_deg: float) -> float:
    worst = 0.0
    for k in range(72):
        p = tilt_from_polar(math.radians(alpha_deg), 2 * math.pi * k / 72)
        z = lvdt.bellows_from_tilt_exact(D, H, *p)
        worst = max(worst, angle_between_tips(*p, *lvdt.tilt_from_bellows(D, *z)))
    return math.degrees(worst)


@pytest.mark.parametrize("alpha_deg", [0.0, 1.0, 10.0, 30.0, 45.0])
@pytest.mark.parametrize("phi_deg", [-170.0, -60.0, 0.0, 33.0, 90.0, 200.0])
def test_exact_forward_is_the_geometry(alpha_deg: float, phi_deg: float) -> None:
    a, f = math.radians(alpha_deg), math.radians(phi_deg)
    ref = bellows_ref(a, f)
    p = tilt_from_polar(a, f)
    np.testing.assert_allclose(lvdt.bellows_from_tilt_exact(D, H, *p), ref, atol=1e-15)
    # The sensor's closed form (hal.sim.sensor) is the same map, without cancellation.
    np.testing.assert_allclose(bellows_from_tilt(D, H, *p), ref, atol=1e-15)


def test_linear_forward_is_exact_to_third_order() -> None:
    """``z - d B^T p`` shrinks as ``alpha^4``: with ``m = (B^T p)_i``,
    ``z = sqrt(h^2 + 2 h d m + 2 d^2 m^2 / (1 + c)) - h = d m + d^2 m^2 (1 - c) / (2 h (1 + c))
    + ...`` and ``1 - c ~ alpha^2 / 2``: the second-order terms cancel."""
    errors = []
    for alpha_deg in (1.0, 2.0, 4.0):
        p = tilt_from_polar(math.radians(alpha_deg), 0.7)
        z = np.array(lvdt.bellows_from_tilt_exact(D, H, *p))
        errors.append(np.abs(z - lvdt.bellows_from_tilt_linear(D, *p)).max())
    assert errors[1] / errors[0] == pytest.approx(16.0, rel=0.05)
    assert errors[2] / errors[1] == pytest.approx(16.0, rel=0.05)


def test_closed_form_inverse_error_is_design_notes_figures() -> None:
    """docs/design.md: about 0.001 deg at 10 deg and 0.1 deg at 30 deg.

    Measured (worst over phi): 0.00109 deg at 10 deg, 0.112 deg at 30 deg.
    """
    at_10 = _max_closed_form_error_deg(10.0)
    at_30 = _max_closed_form_error_deg(30.0)
    assert 3e-4 < at_10 < 3e-3
    assert 0.03 < at_30 < 0.3
    # The linear map is exact to third order, so the error grows as alpha^4 (3^4 = 81)
    # and a little faster at 30 deg (higher orders): 103 measured.
    assert 70.0 < at_30 / at_10 < 130.0


@pytest.mark.parametrize("alpha_deg", [0.0, 5.0, 10.0, 20.0, 30.0])
def test_exact_inverse_round_trip(alpha_deg: float) -> None:
    """Three chord steps (the default) leave < 1e-6 deg up to 30 deg (4e-7 deg at 30)."""
    for k in range(36):
        p = tilt_from_polar(math.radians(alpha_deg), 2 * math.pi * k / 36)
        z = lvdt.bellows_from_tilt_exact(D, H, *p)
        q = lvdt.tilt_from_bellows_exact(D, H, *z)
        assert math.degrees(angle_between_tips(*p, *q)) < 1e-6


def test_common_mode_displacement_cancels() -> None:
    p = tilt_from_polar(math.radians(25.0), 1.1)
    z = lvdt.bellows_from_tilt_exact(D, H, *p)
    for common in (-3e-3, 1e-6, 2e-3):
        shifted = [zi + common for zi in z]
        np.testing.assert_allclose(
            lvdt.tilt_from_bellows(D, *shifted), lvdt.tilt_from_bellows(D, *z), atol=1e-15
        )


@pytest.mark.slow
@given(
    alpha=st.floats(min_value=0.0, max_value=math.radians(45.0)),
    phi=st.floats(min_value=-math.pi, max_value=math.pi),
    ratio=st.floats(min_value=0.1, max_value=0.7),
    h=st.floats(min_value=0.03, max_value=0.1),
)
@settings(max_examples=300, deadline=None)
def test_round_trips_over_the_workspace(alpha: float, phi: float, ratio: float, h: float) -> None:
    """Up to 45 deg and ``d / h`` up to 0.7 (the finger: 0.3).  The chord iteration's
    contraction is the relative size of the nonlinear terms: at ``d = h`` and 45 deg it is
    about 0.5 per step, so the model's default of 3 steps is for the real geometry only."""
    d = ratio * h
    p = tilt_from_polar(alpha, phi)
    # linear forward and closed-form inverse are exact inverses of each other
    z_lin = lvdt.bellows_from_tilt_linear(d, *p)
    np.testing.assert_allclose(lvdt.tilt_from_bellows(d, *z_lin), p, atol=1e-14)
    # exact forward and the chord iteration (enough steps) round-trip to rounding
    z = lvdt.bellows_from_tilt_exact(d, h, *p)
    q = lvdt.tilt_from_bellows_exact(d, h, *z, iterations=30)
    assert angle_between_tips(*p, *q) < 1e-12
    # the sensor's closed form agrees with the model's exact map
    np.testing.assert_allclose(
        bellows_from_tilt(d, h, *p), z, atol=1e-16 + 1e-13 * max(map(abs, z))
    )
