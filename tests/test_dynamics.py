"""The finger dynamics (``hal.model.dynamics``) against independent models.

References, each written here from first principles and integrated with scipy (DOP853):

* Euler's equation ``A wdot + w x A w = tau`` in the body frame, projected on the joint
  coordinates ``q = (alpha, phi)`` with the body-frame Jacobian (Eq. 10-11 with the third
  row ``-(1 - cos alpha)``), with the bellows' elastic and damping generalised forces;
* the Lagrange form of docs/design.md, ``M = I1 diag(1, sin^2 a)``,
  ``Omega = I1 (sin a cos a phidot^2, -2 sin a cos a alphadot phidot)``;
* a planar swing through the centre, a rigid rotation about a fixed axis:
  ``I1 theta'' = -k theta``, solved in closed form.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
from numpy.typing import NDArray
from scipy.integrate import solve_ivp

from hal.model.dynamics import (
    DynamicsCoefficients,
    alpha_over_sin,
    mechanical_energy,
    tilt_acceleration,
)
from hal.model.params import FingerParams

Array = NDArray[np.float64]
Rhs = Callable[[float, Array], Array]

PARAMS = FingerParams()
I1 = PARAMS.inertia_kgm2
K = PARAMS.bending_stiffness_nm_per_rad
B = PARAMS.damping_nms_per_rad
RTOL, ATOL = 1e-11, 1e-13

# A spinning, tilted finger: phidot large, so the third row of J matters.
POLAR0 = (0.5, 0.3, 0.4, 6.0)  # alpha, phi, alphadot, phidot
# Tip speed sin(0.6) * 7 = 3.95 rad/s, inside the default reference envelope (4 rad/s).
SPIN0 = (0.6, 0.3, 0.0, 7.0)


# -- the references ------------------------------------------------------------------------------
def jac_body(a: float, f: float, sign: float = -1.0) -> Array:
    """Body-frame Jacobian (``sign=-1``) or, with ``sign=+1``, Eq. 6 as printed."""
    ca, sa, cf, sf = math.cos(a), math.sin(a), math.cos(f), math.sin(f)
    return np.array([[cf, -sa * sf], [sf, sa * cf], [0.0, sign * (1.0 - ca)]])


def jac_dot(a: float, f: float, ad: float, fd: float, sign: float = -1.0) -> Array:
    """Time derivative of ``jac_body`` along ``(ad, fd)``, by hand."""
    ca, sa, cf, sf = math.cos(a), math.sin(a), math.cos(f), math.sin(f)
    return np.array(
        [
            [-sf * fd, -(ca * sf * ad + sa * cf * fd)],
            [cf * fd, ca * cf * ad - sa * sf * fd],
            [0.0, sign * sa * ad],
        ]
    )


def euler_rhs(
    torque: Callable[[float], Sequence[float]],
    *,
    sign: float = -1.0,
    stiffness: float = K,
    damping: float = B,
) -> Rhs:
    """Eq. 10-11 with Euler's equation: ``J^T A J qdd = -J^T A Jdot qd - J^T (w x A w) + Q``.

    ``Q = J^T tau_body - k (alpha, 0) - b J^T diag(1,1,0) J qd``: the elastic potential
    ``k alpha^2 / 2`` and the Rayleigh damping ``b |u_dot|^2 / 2`` of the model.
    """
    inertia = np.diag([I1, I1, 0.0])
    transverse = np.diag([1.0, 1.0, 0.0])

    def rhs(t: float, y: Array) -> Array:
        a, f, ad, fd = y
        qd = np.array([ad, fd])
        j = jac_body(a, f, sign)
        w = j @ qd
        tau = np.array([*torque(t), 0.0])
        m = j.T @ inertia @ j
        rhs_v = (
            -j.T @ inertia @ jac_dot(a, f, ad, fd, sign) @ qd
            - j.T @ np.cross(w, inertia @ w)
            + j.T @ tau
            - np.array([stiffness * a, 0.0])
            - damping * j.T @ transverse @ j @ qd
        )
        qdd = np.linalg.solve(m, rhs_v)
        return np.array([ad, fd, qdd[0], qdd[1]])

    return rhs


def lagrange_rhs(
    torque: Callable[[float], Sequence[float]], *, stiffness: float = K, damping: float = B
) -> Rhs:
    """docs/design.md's Lagrange form in ``(alpha, phi)``, with ``J*^T tau`` as the torque."""

    def rhs(t: float, y: Array) -> Array:
        a, f, ad, fd = y
        sa, ca = math.sin(a), math.cos(a)
        tx, ty = torque(t)
        # J*^T tau* with J* = [[cf, -sa sf], [sf, sa cf]]
        qa = math.cos(f) * tx + math.sin(f) * ty - stiffness * a - damping * ad
        qf = sa * (-math.sin(f) * tx + math.cos(f) * ty) - damping * sa * sa * fd
        add = (I1 * sa * ca * fd * fd + qa) / I1
        fdd = (-2.0 * I1 * sa * ca * ad * fd + qf) / (I1 * sa * sa)
        return np.array([ad, fd, add, fdd])

    return rhs


def tilt_rhs(torque: Callable[[float], Sequence[float]], coef: DynamicsCoefficients) -> Rhs:
    """The model under test: ``tilt_acceleration`` in ``p``."""

    def rhs(t: float, y: Array) -> Array:
        tx, ty = torque(t)
        a1, a2 = tilt_acceleration(coef, y[0], y[1], y[2], y[3], tx, ty)
        return np.array([y[2], y[3], a1, a2])

    return rhs


def integrate(
    rhs: Rhs, y0: Sequence[float], t_end: float, breaks: Sequence[float] = (), samples: int = 51
) -> tuple[Array, Array]:
    """Integrate piecewise between the torque's switching times; states at ``samples`` times."""
    t_eval = np.linspace(0.0, t_end, samples)
    edges = [0.0, *[b for b in breaks if 0.0 < b < t_end], t_end]
    y = np.asarray(y0, dtype=float)
    out = np.empty((samples, len(y)))
    for t0, t1 in itertools.pairwise(edges):
        inside = (t_eval >= t0) & (t_eval < t1)
        if t1 == t_end:
            inside |= t_eval == t_end
        n = int(inside.sum())
        times = t_eval[inside] if n and t_eval[inside][-1] == t1 else np.append(t_eval[inside], t1)
        sol = solve_ivp(rhs, (t0, t1), y, method="DOP853", rtol=RTOL, atol=ATOL, t_eval=times)
        assert sol.success, sol.message
        out[inside] = sol.y[:, :n].T
        y = sol.y[:, -1]
    return t_eval, out


def polar_to_tilt_state(a: float, f: float, ad: float, fd: float) -> list[float]:
    sa, ca, sf, cf = math.sin(a), math.cos(a), math.sin(f), math.cos(f)
    return [sa * cf, sa * sf, ca * cf * ad - sa * sf * fd, ca * sf * ad + sa * cf * fd]


def tip(a: float, f: float) -> Array:
    return np.array([math.sin(a) * math.sin(f), -math.sin(a) * math.cos(f), math.cos(a)])


def tip_from_tilt(p1: float, p2: float) -> Array:
    return np.array([p2, -p1, math.sqrt(1.0 - p1 * p1 - p2 * p2)])


def angle(u: Array, w: Array) -> float:
    """Angle [rad] between two unit vectors, accurate for small angles too."""
    return math.atan2(float(np.linalg.norm(np.cross(u, w))), float(u @ w))


def tip_error_rad(polar: Array, tilt: Array) -> float:
    """Largest angle between the finger directions of two sampled trajectories."""
    return max(
        angle(tip(a, f), tip_from_tilt(p1, p2))
        for (a, f, _, _), (p1, p2, _, _) in zip(polar, tilt, strict=True)
    )


def constant(tx: float, ty: float) -> Callable[[float], tuple[float, float]]:
    def fn(t: float) -> tuple[float, float]:
        del t  # the torque does not depend on time
        return (tx, ty)

    return fn


def switching(period_s: float) -> tuple[Callable[[float], tuple[float, float]], list[float]]:
    """One coil at a time (Eq. 30), cycling 1 -> 2 -> 3 -> off every ``period_s``."""
    dirs = ((1.0, 0.0), (-0.5, math.sqrt(3) / 2), (-0.5, -math.sqrt(3) / 2), (0.0, 0.0))
    torque = 0.3 * PARAMS.coil_torque_nm

    def fn(t: float) -> tuple[float, float]:
        d = dirs[int(t / period_s + 1e-9) % 4]
        return (torque * d[0], torque * d[1])

    return fn, [k * period_s for k in range(1, 1000)]


COEF = DynamicsCoefficients.from_params(PARAMS)


# -- tests --------------------------------------------------------------------------------
def test_euler_with_body_jacobian_equals_lagrange_pointwise() -> None:
    """The two references are the same ODE (an algebraic identity, checked at random states)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        y = np.array([rng.uniform(0.1, 1.3), rng.uniform(-3, 3), *rng.normal(0, 3, 2)])
        tau = tuple(rng.normal(0, 0.2, 2))
        e = euler_rhs(constant(*tau))(0.0, y)
        lag = lagrange_rhs(constant(*tau))(0.0, y)
        np.testing.assert_allclose(e, lag, rtol=1e-10, atol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("case", ["free", "constant_torque", "switching_torque"])
def test_tilt_model_agrees_with_euler_body_frame(case: str) -> None:
    """``tilt_acceleration`` in ``p`` and Euler's equation in ``(alpha, phi)``: < 1e-8 rad
    between the finger directions over 0.8 s (spinning, elastic, damped, driven).

    Measured: 4e-12 (free), 3e-12 (constant torque), 6e-11 rad (switching torque)."""
    breaks: list[float] = []
    if case == "free":
        torque = constant(0.0, 0.0)
    elif case == "constant_torque":
        torque = constant(0.02, -0.015)
    else:
        torque, breaks = switching(0.05)
    t_end = 0.8
    _, polar = integrate(euler_rhs(torque), POLAR0, t_end, breaks)
    assert polar[:, 0].min() > 0.005  # the (alpha, phi) reference stays off the singularity
    _, tilt = integrate(tilt_rhs(torque, COEF), polar_to_tilt_state(*POLAR0), t_end, breaks)
    assert tip_error_rad(polar, tilt) < 1e-8


@pytest.mark.slow
def test_tilt_model_agrees_with_lagrange() -> None:
    """Measured: 1.5e-10 rad over 1 s of switching torque."""
    torque, breaks = switching(0.07)
    _, polar = integrate(lagrange_rhs(torque), POLAR0, 1.0, breaks)
    _, tilt = integrate(tilt_rhs(torque, COEF), polar_to_tilt_state(*POLAR0), 1.0, breaks)
    assert tip_error_rad(polar, tilt) < 1e-8


@pytest.mark.slow
def test_printed_eq6_jacobian_drifts_from_the_true_motion() -> None:
    """docs/design.md: Eq. 10-11 with the inertial Eq. 6 Jacobian in Euler's equation leave
    the true rigid-body motion by more than a degree within half a second.

    Measured for this spin (3.95 rad/s tip speed): 2.2 degrees at t = 0.15 s; slower spins
    drift less (0.5 degree at phidot = 3 rad/s, alpha = 0.5), the error scales with
    ``(1 - cos alpha) phidot``.  The body-frame form and Lagrange agree to < 1e-8 rad.
    """
    torque = constant(0.0, 0.0)
    _, true = integrate(euler_rhs(torque), SPIN0, 0.5)
    _, printed = integrate(euler_rhs(torque, sign=+1.0), SPIN0, 0.5)
    _, lagrange = integrate(lagrange_rhs(torque), SPIN0, 0.5)

    def drift(traj: Array) -> float:
        return max(
            angle(tip(a, f), tip(b, g))
            for (a, f, _, _), (b, g, _, _) in zip(true, traj, strict=True)
        )

    assert math.degrees(drift(printed)) > 1.0
    assert drift(lagrange) < 1e-8


def test_energy_is_conserved_without_damping_or_torque() -> None:
    params = FingerParams(damping_nms_per_rad=0.0)
    coef = DynamicsCoefficients.from_params(params)
    y0 = polar_to_tilt_state(*POLAR0)
    _, traj = integrate(tilt_rhs(constant(0.0, 0.0), coef), y0, 1.0)
    e = [mechanical_energy(params, *row) for row in traj]
    assert max(e) - min(e) < 1e-9 * e[0]
    # mechanical_energy against the polar form I1/2 (ad^2 + sin^2 a fd^2) + k a^2 / 2.
    a, _, ad, fd = POLAR0
    ref = 0.5 * I1 * (ad**2 + math.sin(a) ** 2 * fd**2) + 0.5 * K * a * a
    assert e[0] == pytest.approx(ref, rel=1e-13)


def test_damping_dissipates_energy() -> None:
    y0 = polar_to_tilt_state(*POLAR0)
    _, traj = integrate(tilt_rhs(constant(0.0, 0.0), COEF), y0, 0.5)
    e = np.array([mechanical_energy(PARAMS, *row) for row in traj])
    assert np.all(np.diff(e) < 0.0)


def test_straight_line_through_the_centre_is_a_planar_swing() -> None:
    """A swing in the plane phi = 0 through alpha = 0: rotation about the fixed x axis by a
    signed angle theta, ``I1 theta'' = -k theta``, so ``p1 = sin theta(t)`` exactly."""
    params = FingerParams(damping_nms_per_rad=0.0)
    coef = DynamicsCoefficients.from_params(params)
    theta0, rate0 = -0.4, 9.0  # passes the centre several times in 1 s
    omega = math.sqrt(K / I1)
    t, traj = integrate(
        tilt_rhs(constant(0.0, 0.0), coef),
        [math.sin(theta0), 0.0, math.cos(theta0) * rate0, 0.0],
        1.0,
        samples=401,
    )
    theta = theta0 * np.cos(omega * t) + rate0 / omega * np.sin(omega * t)
    assert np.sum(np.diff(np.sign(theta)) != 0) >= 4
    np.testing.assert_allclose(traj[:, 0], np.sin(theta), atol=1e-9)
    np.testing.assert_allclose(
        traj[:, 2],
        np.cos(theta) * (-theta0 * omega * np.sin(omega * t) + rate0 * np.cos(omega * t)),
        atol=1e-8,
    )
    np.testing.assert_array_equal(traj[:, 1], 0.0)
    e = [mechanical_energy(params, *row) for row in traj]
    assert max(e) - min(e) < 1e-10 * e[0]


def test_acceleration_is_smooth_through_the_centre() -> None:
    """``tilt_acceleration`` is continuous at p = 0 (no 1/sin alpha anywhere)."""
    v, tau = (0.7, -0.2), (0.01, 0.02)
    at_zero = tilt_acceleration(COEF, 0.0, 0.0, *v, *tau)
    # Every p-dependent term is p times something bounded: (k + |tau| + b |v|)/I1 + |v|^2.
    bound = (K + 0.03 + B) / I1 + 1.0
    for eps in (1e-4, 1e-7, 1e-10):
        near = tilt_acceleration(COEF, eps, -eps, *v, *tau)
        np.testing.assert_allclose(near, at_zero, atol=2.0 * bound * eps)
    assert alpha_over_sin(0.0) == 1.0
    assert alpha_over_sin(1e-5) == pytest.approx(math.asin(1e-5) / 1e-5, rel=1e-15)
    assert alpha_over_sin(0.5) == pytest.approx(math.asin(0.5) / 0.5, rel=1e-15)
