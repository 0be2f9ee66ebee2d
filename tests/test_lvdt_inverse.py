"""The controller's precomputed exact LVDT inverse against the model's and the geometry."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hal.model.kinematics import angle_between_tips, tilt_from_polar
from hal.model.lvdt import (
    ExactForward,
    ExactInverse,
    bellows_from_tilt_exact,
    bellows_from_tilt_geometric,
    tilt_from_bellows_exact,
)

D, H = 0.015, 0.050
alphas = st.floats(min_value=0.0, max_value=30.0)
phis = st.floats(min_value=-180.0, max_value=180.0)


@given(alphas, phis, st.integers(min_value=1, max_value=3))
def test_precomputed_inverse_equals_model_function(a: float, f: float, passes: int) -> None:
    p = tilt_from_polar(math.radians(a), math.radians(f))
    z = bellows_from_tilt_geometric(D, H, *p)
    got = ExactInverse(D, H, passes).tilt(*z)
    ref = tilt_from_bellows_exact(D, H, *z, iterations=passes)
    assert abs(got[0] - ref[0]) < 1e-15
    assert abs(got[1] - ref[1]) < 1e-15


@given(alphas, phis)
def test_one_pass_is_within_its_documented_error(a: float, f: float) -> None:
    """One pass: below 9e-4 deg up to 30 deg (docstring of tilt_from_bellows_exact)."""
    p = tilt_from_polar(math.radians(a), math.radians(f))
    z = bellows_from_tilt_geometric(D, H, *p)
    q = ExactInverse(D, H, 1).tilt(*z)
    assert math.degrees(angle_between_tips(*p, *q)) < 9e-4


@pytest.mark.slow
@given(st.lists(st.floats(min_value=-1.0, max_value=1.0), min_size=3, max_size=3))
def test_inverse_is_total_on_garbage(z: list[float]) -> None:
    """Any finite reading, physical or not, gives finite numbers and never raises."""
    p1, p2 = ExactInverse(D, H, 2).tilt(*z)
    assert math.isfinite(p1)
    assert math.isfinite(p2)


@given(alphas, phis)
def test_precomputed_bellows_sum_equals_the_geometric_forward_map(a: float, f: float) -> None:
    """The supervisor's common mode: the rotation's bellows summed, by another route."""
    p = tilt_from_polar(math.radians(a), math.radians(f))
    got = ExactForward(D, H).bellows_sum(*p)
    assert abs(got - sum(bellows_from_tilt_exact(D, H, *p))) < 1e-17  # a few ulp of mm
    # The geometric route subtracts h (5 cm) from each length: about 1e-17 m of rounding.
    assert abs(got - sum(bellows_from_tilt_geometric(D, H, *p))) < 1e-16


def test_the_bellows_sum_of_an_unknown_tilt_is_nan() -> None:
    assert math.isnan(ExactForward(D, H).bellows_sum(math.nan, 0.0))
