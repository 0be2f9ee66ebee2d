"""How poses are shown to people (``gripperd.display``): degrees, the tilt plane, jogs."""

from __future__ import annotations

import math

import pytest

from gripperd import display


@pytest.mark.parametrize(
    ("p1", "p2"), [(0.3, 0.1), (-0.2, 0.25), (0.0, -0.4), (-0.45, -0.05), (0.01, 0.0)]
)
def test_a_jog_to_the_shown_point_goes_to_the_shown_pose(p1: float, p2: float) -> None:
    """``polar_of_xy`` inverts the tilt plane: a jog to a pose's x/y targets its alpha/phi."""
    alpha, phi = display.polar_of_xy(*display.plane_deg(p1, p2))
    want_alpha, want_phi = display.polar_deg(p1, p2)
    assert alpha == pytest.approx(want_alpha, abs=1e-12)
    if math.isnan(want_phi):  # too near the centre to show a phi: the plane still has one
        assert phi == pytest.approx(math.degrees(math.atan2(p2, p1)), abs=1e-9)
    else:
        assert phi == pytest.approx(want_phi, abs=1e-9)


def test_the_centre_is_alpha_0_phi_0() -> None:
    assert display.polar_of_xy(0.0, 0.0) == (0.0, 0.0)
    assert display.plane_deg(0.0, 0.0) == (0.0, 0.0)
    assert display.polar_of_xy(0.0, -3.0) == pytest.approx((3.0, -90.0))
