"""Finger kinematics against independent constructions: elementary rotations, Rodrigues,
scipy's rotations, finite differences of R along trajectories, and virtual work."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from hal.model import geometry, kinematics

Matrix = NDArray[np.float64]

# Away from the centre (phi undefined) and from the hemisphere's edge.
ALPHAS = (0.05, 0.3, 0.7, 1.2)
PHIS = (-2.9, -1.0, 0.0, 0.4, 2.0, 3.1)
POSES = [(a, f) for a in ALPHAS for f in PHIS]


def rot_x(a: float) -> Matrix:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_z(a: float) -> Matrix:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def r_ref(alpha: float, phi: float) -> Matrix:
    """docs/design.md's construction of Eq. 2: ``Rz(phi) Rx(alpha) Rz(-phi)``."""
    return rot_z(phi) @ rot_x(alpha) @ rot_z(-phi)


def r_ref_tilt(p1: float, p2: float) -> Matrix:
    """The same rotation, from a tilt vector through polar coordinates (numpy only)."""
    alpha = math.asin(math.hypot(p1, p2))
    return r_ref(alpha, math.atan2(p2, p1))


def skew(v: Matrix) -> Matrix:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def vee(m: Matrix) -> Matrix:
    """The vector of the skew-symmetric part of ``m``."""
    return 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


# -- Eq. 2 ---------------------------------------------------------------------------------
@pytest.mark.parametrize(("alpha", "phi"), POSES)
def test_eq2_is_rz_rx_rz(alpha: float, phi: float) -> None:
    np.testing.assert_allclose(kinematics.rotation(alpha, phi), r_ref(alpha, phi), atol=1e-15)


@pytest.mark.parametrize(("alpha", "phi"), POSES)
def test_eq2_is_rotation_by_alpha_about_n(alpha: float, phi: float) -> None:
    n = np.array([math.cos(phi), math.sin(phi), 0.0])
    k = skew(n)
    rodrigues = np.eye(3) + math.sin(alpha) * k + (1.0 - math.cos(alpha)) * (k @ k)
    scipy_r = Rotation.from_rotvec(alpha * n).as_matrix()
    r = kinematics.rotation(alpha, phi)
    np.testing.assert_allclose(r, rodrigues, atol=1e-15)
    np.testing.assert_allclose(r, scipy_r, atol=1e-14)
    # Eq. 3-4: theta = alpha and the rotation vector w = n tan(alpha / 2).
    w = Rotation.from_matrix(r).as_rotvec()
    np.testing.assert_allclose(w, alpha * n, atol=1e-12)


@pytest.mark.parametrize(("alpha", "phi"), POSES)
def test_rotation_from_tilt_and_tip_direction(alpha: float, phi: float) -> None:
    p1, p2 = math.sin(alpha) * math.cos(phi), math.sin(alpha) * math.sin(phi)
    r = r_ref(alpha, phi)
    np.testing.assert_allclose(kinematics.rotation_from_tilt(p1, p2), r, atol=1e-15)
    np.testing.assert_allclose(kinematics.tip_direction(alpha, phi), r[:, 2], atol=1e-15)
    np.testing.assert_allclose(kinematics.tip_direction_from_tilt(p1, p2), r[:, 2], atol=1e-15)


def test_rotation_from_tilt_at_the_centre_is_identity() -> None:
    np.testing.assert_array_equal(kinematics.rotation_from_tilt(0.0, 0.0), np.eye(3))


# -- Eq. 6 and the body-frame Jacobian --------------------------------------------------------
def _trajectory(t: float) -> tuple[float, float, float, float]:
    """A smooth test trajectory ``(alpha, phi, alpha_dot, phi_dot)``."""
    alpha = 0.6 + 0.3 * math.sin(2.0 * t)
    phi = 0.5 + 1.5 * t + 0.2 * math.cos(3.0 * t)
    return (alpha, phi, 0.6 * math.cos(2.0 * t), 1.5 - 0.6 * math.sin(3.0 * t))


@pytest.mark.parametrize("t", [0.0, 0.3, 0.9, 1.7, 2.4])
def test_eq6_is_the_inertial_angular_velocity(t: float) -> None:
    dt = 1e-6
    alpha, phi, ad, fd = _trajectory(t)
    r = r_ref(alpha, phi)
    r_dot = (r_ref(*_trajectory(t + dt)[:2]) - r_ref(*_trajectory(t - dt)[:2])) / (2.0 * dt)
    qdot = np.array([ad, fd])
    omega_inertial = vee(r_dot @ r.T)
    omega_body = vee(r.T @ r_dot)
    np.testing.assert_allclose(
        kinematics.jacobian_inertial(alpha, phi) @ qdot, omega_inertial, atol=1e-8
    )
    np.testing.assert_allclose(kinematics.jacobian_body(alpha, phi) @ qdot, omega_body, atol=1e-8)
    # The two frames are related by R, and they differ (third row) when phi moves.
    np.testing.assert_allclose(r @ omega_body, omega_inertial, atol=1e-8)
    assert abs(omega_body[2] - omega_inertial[2]) > 0.1 * abs(fd) * (1.0 - math.cos(alpha))


@pytest.mark.parametrize(("alpha", "phi"), POSES)
def test_jacobian_star_blocks_and_determinant(alpha: float, phi: float) -> None:
    ji = kinematics.jacobian_inertial(alpha, phi)
    jb = kinematics.jacobian_body(alpha, phi)
    js = np.array(kinematics.jacobian_star(alpha, phi)).reshape(2, 2)
    np.testing.assert_array_equal(ji[:2], jb[:2])
    np.testing.assert_array_equal(js, ji[:2])
    assert np.linalg.det(js) == pytest.approx(math.sin(alpha), abs=1e-15)
    assert jb[2, 1] == pytest.approx(-(1.0 - math.cos(alpha)), abs=1e-16)
    # The controller's claim: tau has no z component, so J^T tau is the same for both.
    tau = np.array([0.3, -0.7, 0.0])
    np.testing.assert_allclose(ji.T @ tau, jb.T @ tau, atol=1e-16)
    np.testing.assert_allclose(ji.T @ tau, js.T @ tau[:2], atol=1e-16)


# -- the torque-plane map G(p) and virtual work ----------------------------------------------
def _g_ref(p1: float, p2: float) -> Matrix:
    c = math.sqrt(1.0 - p1 * p1 - p2 * p2)
    p = np.array([p1, p2])
    return np.eye(2) + np.outer(p, p) / (c * (1.0 + c))


def _body_jacobian_in_p(p1: float, p2: float) -> Matrix:
    """``d omega_body / d pdot`` (3 x 2): columns ``vee(R^T dR/dp_j)`` by central differences."""
    h = 1e-6
    r = r_ref_tilt(p1, p2)
    cols = []
    for dp in ((h, 0.0), (0.0, h)):
        dr = (r_ref_tilt(p1 + dp[0], p2 + dp[1]) - r_ref_tilt(p1 - dp[0], p2 - dp[1])) / (2 * h)
        cols.append(vee(r.T @ dr))
    return np.array(cols).T


TILTS = [(0.0, 0.0), (1e-3, -2e-3), (0.2, 0.1), (-0.4, 0.3), (0.1, -0.6), (-0.5, -0.5)]


@pytest.mark.parametrize(("p1", "p2"), TILTS)
def test_torque_plane_map_is_g(p1: float, p2: float) -> None:
    g = _g_ref(p1, p2)
    for s in ((1.0, 0.0), (0.0, 1.0), (0.3, -0.8)):
        np.testing.assert_allclose(kinematics.torque_plane_map(p1, p2, *s), g @ s, atol=1e-15)


@pytest.mark.parametrize(("p1", "p2"), [t for t in TILTS if t != (0.0, 0.0)])
def test_g_is_the_generalised_force_of_a_body_torque(p1: float, p2: float) -> None:
    """Virtual work: ``Q = (d omega_body / d pdot)^T tau`` equals ``G(p) tau*``, so the power
    of ``tau`` along any ``sigma`` is ``sigma^T G tau*`` (what the tilt controller uses)."""
    jp = _body_jacobian_in_p(p1, p2)
    rng = np.random.default_rng(7)
    for _ in range(5):
        tau = np.array([*rng.normal(size=2), 0.0])
        sigma = rng.normal(size=2)
        q = jp.T @ tau
        g_tau = np.array(kinematics.torque_plane_map(p1, p2, tau[0], tau[1]))
        np.testing.assert_allclose(g_tau, q, atol=1e-8)
        assert sigma @ g_tau == pytest.approx(sigma @ q, abs=1e-8)
        # G is symmetric, so sigma^T G tau = (G sigma)^T tau.
        g_sigma = np.array(kinematics.torque_plane_map(p1, p2, sigma[0], sigma[1]))
        assert g_sigma @ tau[:2] == pytest.approx(sigma @ g_tau, abs=1e-12)


def test_torque_plane_map_is_identity_at_the_centre() -> None:
    assert kinematics.torque_plane_map(0.0, 0.0, 0.3, -0.2) == (0.3, -0.2)


# -- coordinates ---------------------------------------------------------------------------------
@pytest.mark.slow
@given(
    alpha=st.floats(min_value=1e-6, max_value=1.5),
    phi=st.floats(min_value=-math.pi + 1e-9, max_value=math.pi),
)
@settings(max_examples=300, deadline=None)
def test_polar_tilt_round_trip(alpha: float, phi: float) -> None:
    p = kinematics.tilt_from_polar(alpha, phi)
    a2, f2 = kinematics.polar_from_tilt(*p)
    assert a2 == pytest.approx(alpha, abs=1e-12, rel=1e-9)
    assert math.remainder(f2 - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9 / alpha)
    assert kinematics.tilt_angle(*p) == pytest.approx(alpha, abs=1e-12, rel=1e-9)
    assert np.allclose(kinematics.tilt_from_polar(a2, f2), p, atol=1e-15)


def test_polar_at_the_centre() -> None:
    assert kinematics.polar_from_tilt(0.0, 0.0) == (0.0, 0.0)


def test_polar_of_an_unknown_tilt_is_unknown_not_90_deg() -> None:
    """A NaN reading gave alpha = pi/2 (``min(1.0, nan)`` is 1.0): a finger shown at 90 deg."""
    assert math.isnan(kinematics.polar_from_tilt(math.nan, 0.1)[0])
    assert math.isnan(kinematics.polar_from_tilt(0.1, math.nan)[0])
    assert kinematics.polar_from_tilt(1.0, 1e-3)[0] == math.pi / 2  # |p| > 1: saturates
    assert math.isnan(kinematics.tilt_angle(math.nan, 0.0))
    assert kinematics.tilt_angle(0.6, 0.8 + 1e-9) == math.pi / 2


@pytest.mark.parametrize("t", [0.0, 0.5, 1.3])
def test_tilt_rate_from_polar_is_the_derivative(t: float) -> None:
    dt = 1e-6
    alpha, phi, ad, fd = _trajectory(t)
    p_plus = np.array(kinematics.tilt_from_polar(*_trajectory(t + dt)[:2]))
    p_minus = np.array(kinematics.tilt_from_polar(*_trajectory(t - dt)[:2]))
    rate = kinematics.tilt_rate_from_polar(alpha, phi, ad, fd)
    np.testing.assert_allclose(rate, (p_plus - p_minus) / (2 * dt), atol=1e-8)


@pytest.mark.slow
@given(
    a=st.floats(min_value=0.0, max_value=1.4),
    f=st.floats(min_value=-math.pi, max_value=math.pi),
    b=st.floats(min_value=0.0, max_value=1.4),
    g=st.floats(min_value=-math.pi, max_value=math.pi),
)
@settings(max_examples=300, deadline=None)
def test_angle_between_tips_is_arccos_of_the_dot_product(
    a: float, f: float, b: float, g: float
) -> None:
    u = r_ref(a, f)[:, 2]
    w = r_ref(b, g)[:, 2]
    ref = math.acos(max(-1.0, min(1.0, float(u @ w))))
    got = kinematics.angle_between_tips(
        *kinematics.tilt_from_polar(a, f), *kinematics.tilt_from_polar(b, g)
    )
    # arccos itself loses digits near 0: sqrt(eps) ~ 1.5e-8 rad.
    assert got == pytest.approx(ref, abs=3e-8)


def test_angle_between_tips_small_angles_are_accurate() -> None:
    """Where arccos fails (1e-9 rad), the cross-product form stays exact."""
    p = kinematics.tilt_from_polar(0.3, 0.2)
    q = kinematics.tilt_from_polar(0.3 + 1e-9, 0.2)
    assert kinematics.angle_between_tips(*p, *q) == pytest.approx(1e-9, rel=1e-6)


# -- geometry (Eq. 13) ---------------------------------------------------------------------------
def test_bellows_angles_give_eq13_torque_directions() -> None:
    """A push ``F e3`` at ``(d cos b, d sin b, h)`` has torque ``r x F``; its (x, y) over
    ``d F`` must be Eq. 13's columns ``(1, 0), (-1/2, sqrt3/2), (-1/2, -sqrt3/2)``."""
    eq13 = np.array([[1.0, -0.5, -0.5], [0.0, math.sqrt(3) / 2, -math.sqrt(3) / 2]])
    d, h, force = 0.015, 0.05, 20.0
    for i, beta in enumerate(geometry.BELLOWS_ANGLES_RAD):
        arm = np.array([d * math.cos(beta), d * math.sin(beta), h])
        torque = np.cross(arm, [0.0, 0.0, force])
        np.testing.assert_allclose(torque[:2] / (d * force), eq13[:, i], atol=1e-15)
        assert torque[2] == 0.0
        np.testing.assert_allclose(geometry.TORQUE_DIRECTIONS[i], eq13[:, i], atol=1e-15)
        np.testing.assert_allclose(
            geometry.torque_direction_of_bellows(beta), eq13[:, i], atol=1e-15
        )
    forces = (3.0, 1.0, 7.0)
    np.testing.assert_allclose(geometry.actuator_torque(d, forces), d * eq13 @ forces, atol=1e-15)


def test_simplex_contains_the_origin_with_obtuse_angles() -> None:
    """Eq. 26-27: the torque directions sum to zero and meet at 120 degrees."""
    dirs = np.array(geometry.TORQUE_DIRECTIONS)
    np.testing.assert_allclose(dirs.sum(axis=0), 0.0, atol=1e-15)
    for i in range(3):
        for j in range(3):
            if i != j:
                assert dirs[i] @ dirs[j] == pytest.approx(-0.5)


def test_angle_between_tips_of_an_unknown_tilt_is_unknown() -> None:
    """``status`` shows a finger with an unknown pose with no error (null), not 0 or 90 deg."""
    p = kinematics.tilt_from_polar(0.3, 0.2)
    for unknown in ((math.nan, math.nan), (math.nan, 0.1), (0.1, math.nan)):
        assert math.isnan(kinematics.angle_between_tips(*unknown, *p))
        assert math.isnan(kinematics.angle_between_tips(*p, *unknown))
